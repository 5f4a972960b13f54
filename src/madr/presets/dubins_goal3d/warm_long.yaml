# The `warm_search` preset trained half as long again: 24,000 steps (the
# curriculum still ends at step 6,000; labels are made again every 1,000 steps
# after it, 27 datasets in all where `warm_search` makes 19; the learning
# rate's decay stretched over the longer run). At this budget, 3 seeds: MADR
# IOU with the 101-point grid 0.984 +- 0.001 read, 0.983 +- 0.001 raw (every
# seed over 0.98), +0.005 raw over `warm_search` paired (SE 0.0003); closed
# loop 99.7%. 1.3-1.5x the wall time of `warm_search` (3,865 and 4,167 s
# alone on a 2-core CPU). Its stored runs are `reach_avoid.json`'s budget
# `warm_refresh+search100x10_steps24k` (the same training)
# (docs/experiments/2026-12-22-reach-avoid-read.md, "Half as many steps again").
# Vanilla trained the same way: IOU 0.935, closed loop 99.47%, 3 seeds (the
# closed-loop mark met without labels, the IOU mark not)
# (docs/experiments/2026-12-24-reach-avoid-labels-at-the-edge.md).
inherit: dubins_goal3d/warm_search
train: {steps: 24000}
