# The `warm_search` preset trained half as long again: 24,000 steps (the
# curriculum still ends at step 5,000; labels are made again every 1,000 steps
# after it; the learning rate's decay stretched over the longer run). Its
# stored runs are `reach_avoid.json`'s budget
# `warm_refresh+search100x10_steps24k` (the same training). At this budget,
# seeds 0 and 1: MADR IOU with the 41-point grid 0.943 read (0.940 raw, no
# gain over `warm_search`), closed loop 99.2% (99.32 and 99.04%; +0.45 over
# `warm_search` on each seed); 1.8x the wall time of `warm_search` (seed 1,
# alone on a 2-core CPU: 3,784 s against 2,154 s)
# (docs/experiments/2026-12-23-reach-avoid-4d-domain.md).
inherit: double_integrator_goal4d/warm_search
train: {steps: 24000}
