# Reach-avoid for the 13D quadrotor in wind: reach the ball of radius 0.5 m
# around (1.5, 0, 0) within 1 s without touching the pillar. The quadrotor13d
# quick budget (3 x 128, 4,096 points, 6,000 steps; MPC 400 starts, N 50,
# K 5, H 10 x 0.02 s). No grid exists in 13D: `madr verify` certifies it.
inherit: quadrotor13d/quick
system: quadrotor13d_goal
objective: reach_avoid
