# The `warm_refresh` preset with a search twice as wide and twice as deep for
# every label (100 sampled sequences, 10 iterations, where it has 50 and 5),
# 16,000 steps (the curriculum still ends at step 6,000; labels are made again
# every 1,000 steps after it, 19 datasets in all where `warm_refresh` makes
# 15), and the value read clipped to
# the bounds l and g set (`project: read`; training is unchanged by it). At
# this budget, 3 seeds: MADR IOU with the 101-point grid 0.978 +- 0.002 read,
# 0.977 +- 0.002 raw, +0.005 raw over `warm_refresh` paired (SE 0.001);
# closed loop 99.7%. 1.4-2.3x the wall time of `warm_refresh`, most of it
# labels. Its stored runs are `reach_avoid.json`'s budget
# `warm_refresh+search100x10_steps16k` (the same training)
# (docs/experiments/2026-12-22-reach-avoid-read.md, "A wider label search").
inherit: dubins_goal3d/warm_refresh
mpc: {samples: 100, iterations: 10}
train: {steps: 16000}
model: {project: read}
