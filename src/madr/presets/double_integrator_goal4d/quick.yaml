# Reach-avoid, CPU-sized: a point mass in the plane reaching a goal box past a square obstacle
# under a bounded push (4D, grid truth from `madr grid double_integrator_goal4d --objective reach_avoid`).
# 3 x 128 network (omega0 10, the dubins6d quick choice) that also reads the
# terminal value min(-g, l) (boundary_feature), lr 1e-3 cosine to 1e-4 (on
# dubins_goal3d, 5,000 steps: IOU 0.845 against 0.837 at 5e-4 and 0.76 at
# 1e-4; omega0 30: 0.38), 2,048 points per step, 5,000 steps with the
# curriculum reaching T = 3 s at step 4,000.
system: double_integrator_goal4d
objective: reach_avoid
method: vanilla
model: {width: 128, depth: 3, omega0: 10.0, bc_scale: 1.0, boundary_feature: true}
train:
  steps: 5000
  batch_size: 2048
  lr: 1.0e-3
  lr_decay: cosine
  lr_final_fraction: 0.1
  curriculum_steps: 4000
  pde_loss: l1
  seed: 0
  checkpoint_every: 1000
  log_every: 50
# MPC supervision (--method mpc / madr): 300 start states per dataset, N = 50,
# K = 5, H = 10 steps of 0.05 s, refreshed every 0.4 s of curriculum time from
# step 400 (8 datasets per perspective).
mpc:
  samples: 50
  iterations: 5
  horizon_steps: 10
  dt: 0.05
  integrator: rk4
  mode: sbmpc
  dataset_size: 300
  chunk: 300
  refresh_tau: 0.4
  start_step: 400
  batch_size: 1024
  loss: l1
  weight: 1.0
  balance: fixed
