# The `warm` preset with the labels made again every 1,000 steps after the
# curriculum (six more datasets, from the network as it improves, where `warm`
# keeps the one made at step 6,000 to the end). At this budget, 3 seeds: MADR
# IOU with the 101-point grid 0.972 +- 0.001, closed loop 99.8%: no better
# than `warm` (0.972 +- 0.004, 99.7%) in 3D, where it helps in 4D; about 10%
# longer (docs/experiments/2026-12-17-reach-avoid.md, "Labels made again after
# the curriculum").
inherit: dubins_goal3d/warm
mpc: {finetune_refresh_every: 1000}
