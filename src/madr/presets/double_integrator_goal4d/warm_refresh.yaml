# The `warm` preset with the labels made again every 1,000 steps after the
# curriculum (seven more datasets, from the network as it improves, where
# `warm` keeps the one made at step 5,000 to the end). A one-seed screen moved
# the IOU with the 41-point grid from 0.921 to 0.934 and the closed loop from
# 98.9% to 98.2% (docs/experiments/2026-12-17-reach-avoid.md).
inherit: double_integrator_goal4d/warm
mpc: {finetune_refresh_every: 1000}
