# The `hold` preset with MPC labels that do not lean on the network's value:
# each search starts from the searching player's own value-gradient closed
# loop (mpc.warm_start: policy) and runs to the end of the game (30 steps of
# 0.1 s cover T = 3 s, so no cost to go), the opponent playing its gradient at
# the remaining time-to-go. On the `hold` MADR seed-0 network at tau = T such
# control labels are 0.026 from the grid on average where the network is 0.043
# and the paper's 10-step labels 0.06-0.09. At this budget, 3 seeds: MADR IOU
# with the 41-point grid 0.924 +- 0.004 (`hold` 0.881; vanilla, which reads no
# labels, 0.876), closed loop 97.8% (docs/experiments/2026-12-17-reach-avoid.md,
# "Warm-started labels").
inherit: double_integrator_goal4d/hold
mpc: {warm_start: policy, horizon_steps: 30, dt: 0.1, opponent_time: remaining}
