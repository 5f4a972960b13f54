# The `hold` preset with MPC labels that do not lean on the network's value:
# each search starts from the searching player's own value-gradient closed
# loop (mpc.warm_start: policy) and runs to the end of the game (40 steps of
# 0.1 s cover T = 4 s, so no cost to go), the opponent playing its gradient at
# the remaining time-to-go. At this budget, 3 seeds: MADR IOU with the
# 101-point grid 0.972 +- 0.004 (`hold` 0.954; vanilla, which reads no labels,
# 0.920), closed loop 99.7% (docs/experiments/2026-12-17-reach-avoid.md,
# "Warm-started labels").
inherit: dubins_goal3d/hold
mpc: {warm_start: policy, horizon_steps: 40, dt: 0.1, opponent_time: remaining}
