# The focus preset (medium + boundary collocation) with the curriculum reaching
# T = 4 s at half the run (step 6,000 of 12,000) and holding it there for the
# other half. The value's error grows with the time-to-go, and on the quick
# budget (boundary collocation, MADR seed 0) reaching T earlier moved the IOU
# with the grid: at step 4,000 of 5,000 0.939, at 3,000 0.946, at 2,000 0.948,
# at 1,000 0.925 (too fast: the short horizons are not learned first)
# (docs/experiments/2026-12-17-reach-avoid.md, "Tuning"). At this budget, 3
# seeds: MADR IOU 0.954 +- 0.002, vanilla 0.920 +- 0.009 (focus: 0.946, 0.913).
inherit: dubins_goal3d/focus
train: {curriculum_steps: 6000}
