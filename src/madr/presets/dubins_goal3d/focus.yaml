# The medium preset with half of each step's PDE points drawn near the learned
# zero level set (collocation: boundary; the other half uniform). On the quick
# budget, MADR seed 0, it alone moved the IOU with the grid from 0.920 to
# 0.939, where a wider (256) or deeper (4) network, a 25% time margin, a 1 s
# MPC horizon or 3x the label weight did not help
# (docs/experiments/2026-12-17-reach-avoid.md, "Tuning"). At this budget, 3
# seeds: MADR IOU 0.946 +- 0.006 (medium 0.933), vanilla 0.913 (medium 0.878).
inherit: dubins_goal3d/medium
train: {collocation: boundary}
