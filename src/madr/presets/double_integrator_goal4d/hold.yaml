# The medium preset with half of each step's PDE points drawn near the learned
# zero level set (collocation: boundary) and the curriculum reaching T = 3 s at
# step 5,000 of 12,000, then holding it for the rest of the run: the two
# changes that moved dubins_goal3d (its `hold` preset). At this budget, 3
# seeds: MADR IOU with the 41-point grid 0.881 +- 0.017, vanilla 0.876 +- 0.011
# (medium: 0.849, 0.853); closed loop 96.4 / 95.6%
# (docs/experiments/2026-12-17-reach-avoid.md).
inherit: double_integrator_goal4d/medium
train: {collocation: boundary, curriculum_steps: 5000}
