# The `hold` preset with MPC labels that do not lean on the network's value:
# each search starts from the searching player's own value-gradient closed
# loop (mpc.warm_start: policy) and runs to the end of the game (40 steps of
# 0.1 s cover T = 4 s, so no cost to go), the opponent playing its gradient at
# the remaining time-to-go (docs/experiments/2026-12-17-reach-avoid.md,
# "Warm-started labels").
inherit: dubins_goal3d/hold
mpc: {warm_start: policy, horizon_steps: 40, dt: 0.1, opponent_time: remaining}
