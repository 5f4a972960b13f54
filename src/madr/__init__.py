"""madr: MPC-guided adversarial DeepReach for two-player zero-sum HJI reachability."""

__version__ = "0.1.0"
