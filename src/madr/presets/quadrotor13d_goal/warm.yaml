# The quick preset with MPC labels that do not lean on the network's value:
# each search starts from the searching player's own value-gradient closed
# loop (mpc.warm_start: policy) and runs to the end of the game (50 steps of
# 0.02 s cover T = 1 s, so no cost to go), the opponent playing its gradient at
# the remaining time-to-go. The quick preset's 10-step labels (0.2 s of the
# 1 s game, the rest bootstrapped from the network) left MADR's value
# optimistic here; these do not fix it (seed 0: the value claims 3.2% of the
# box, its closed loop reaches the goal safely from 46.6% of that, vanilla
# `quick` 0.36% and 85.9%; docs/experiments/2026-12-17-reach-avoid.md, "Labels
# made again after the curriculum"). A dataset costs about 5 times the quick
# preset's (84 s against 16 s on 2 shared cores).
inherit: quadrotor13d_goal/quick
mpc: {warm_start: policy, horizon_steps: 50, dt: 0.02, opponent_time: remaining}
