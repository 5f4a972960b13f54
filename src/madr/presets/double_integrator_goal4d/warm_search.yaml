# The `warm_refresh` preset with a search twice as wide and twice as deep for
# every label (100 sampled sequences, 10 iterations, where it has 50 and 5),
# 16,000 steps (the curriculum still ends at step 5,000; labels are made again
# every 1,000 steps after it, 10 datasets where `warm_refresh` makes 6), and
# the value read clipped to the bounds l and g set (`project: read`; training
# is unchanged by it). At this budget, 3 seeds: MADR IOU with the 41-point
# grid 0.944 +- 0.000 read, 0.940 +- 0.001 raw, +0.009 raw over `warm_refresh`
# paired (SE 0.002); closed loop 98.5% (unchanged). 1.0-1.1x the wall time of
# `warm_refresh` alone (1.45x with the test suite beside it). Its stored runs
# are `reach_avoid.json`'s budget `warm_refresh+search100x10_steps16k` (the
# same training) (docs/experiments/2026-12-22-reach-avoid-read.md, "The wider
# label search in 4D").
inherit: double_integrator_goal4d/warm_refresh
mpc: {samples: 100, iterations: 10}
train: {steps: 16000}
model: {project: read}
