# The `warm` preset with the labels made again every 1,000 steps after the
# curriculum (six more datasets, from the network as it improves, where `warm`
# keeps the one made at step 6,000 to the end).
inherit: dubins_goal3d/warm
mpc: {finetune_refresh_every: 1000}
