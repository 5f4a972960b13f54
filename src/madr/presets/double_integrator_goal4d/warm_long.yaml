# The `warm_search` preset trained half as long again: 24,000 steps (the
# curriculum still ends at step 5,000; labels are made again every 1,000 steps
# after it; the learning rate's decay stretched over the longer run). Its
# stored runs are `reach_avoid.json`'s budget
# `warm_refresh+search100x10_steps24k` (the same training). At this budget,
# 3 seeds: closed loop 99.18% +- 0.14 (every seed over 99%; +0.71 over
# `warm_search` paired, SE 0.26); MADR IOU with the 41-point grid
# 0.939 +- 0.007 read (0.936 raw, no gain over `warm_search`). 1.8x the wall
# time of `warm_search` (3,784-3,818 s alone on a 2-core CPU)
# (docs/experiments/2026-12-23-reach-avoid-4d-domain.md). Vanilla trained the
# same way: IOU 0.884, closed loop 95.97%, 3 seeds
# (docs/experiments/2026-12-24-reach-avoid-labels-at-the-edge.md).
inherit: double_integrator_goal4d/warm_search
train: {steps: 24000}
