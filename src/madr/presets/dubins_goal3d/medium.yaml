# The quick preset at 3x its budget: 4,096 points per step, 12,000 steps with
# the curriculum reaching T = 4 s at step 10,000, MPC datasets of 600 starts.
inherit: dubins_goal3d/quick
train: {steps: 12000, batch_size: 4096, curriculum_steps: 10000, checkpoint_every: 2000, log_every: 100}
mpc: {dataset_size: 600, start_step: 1000, batch_size: 2048}
