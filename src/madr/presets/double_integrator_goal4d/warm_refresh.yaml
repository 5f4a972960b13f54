# The `warm` preset with the labels made again every 1,000 steps after the
# curriculum (seven more datasets, from the network as it improves, where
# `warm` keeps the one made at step 5,000 to the end). At this budget, 3
# seeds: MADR IOU with the 41-point grid 0.931 +- 0.003 (`warm` 0.924,
# vanilla `hold` 0.876), closed loop 98.5% (`warm` 97.8%); training about 30%
# longer than `warm` (docs/experiments/2026-12-17-reach-avoid.md, "Labels made
# again after the curriculum").
inherit: double_integrator_goal4d/warm
mpc: {finetune_refresh_every: 1000}
