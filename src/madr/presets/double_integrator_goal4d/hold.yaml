# The medium preset with half of each step's PDE points drawn near the learned
# zero level set (collocation: boundary) and the curriculum reaching T = 3 s at
# step 5,000 of 12,000, then holding it for the rest of the run: the two
# changes that moved dubins_goal3d (its `hold` preset). On the quick budget
# with the same two changes (curriculum at step 2,000 of 5,000), 3 seeds:
# MADR IOU 0.869 +- 0.023 against 0.838 stored, vanilla 0.826 +- 0.003
# against 0.822 (docs/experiments/2026-12-17-reach-avoid.md, "Tuning").
inherit: double_integrator_goal4d/medium
train: {collocation: boundary, curriculum_steps: 5000}
