# The best configuration measured by benchmarks/frontier.py (its
# variant madr-focus-lfeat-margin-rel): the medium budget with the work put
# near the learned zero level set, l(x) and the relative pose (the game's
# reduction) as network inputs, and PDE times-to-go up to 1.25 T so that
# tau = T is not at the edge of the trained interval.
# Use it with --method madr (with --method vanilla it is the fair vanilla:
# the same collocation, inputs and times, no MPC; on Dubins it has the same
# IOU and a weaker gradient evader). The 3-seed table:
# docs/experiments/2026-12-14-frontier.md, "Value quality per CPU-minute".
system: dubins6d
objective: avoid
method: vanilla
# l(x) and the pursuer's pose in the evader's frame as inputs
model: {width: 128, depth: 3, omega0: 10.0, bc_scale: 1.0, boundary_feature: true, reduction_feature: true}
train:
  steps: 15000
  batch_size: 4096
  lr: 1.0e-4
  lr_decay: cosine
  lr_final_fraction: 0.1
  curriculum_steps: 12500
  pde_loss: l1
  seed: 0
  checkpoint_every: 1000
  log_every: 100
  collocation: boundary        # PDE points: half uniform, half near |V_theta| small
  time_margin: 0.25            # PDE times-to-go in [0, 1.25 T]; the horizon stays T = 3 s
# MPC supervision (--method mpc / madr): the quick MPC (N = 50, K = 5,
# H = 10 x 0.05 s) with 800 start states per dataset, refreshed every 0.2 s
# of curriculum time from step 1,000 (15 datasets per perspective).
mpc:
  samples: 50
  iterations: 5
  horizon_steps: 10
  dt: 0.05
  integrator: rk4
  mode: sbmpc
  dataset_size: 800
  chunk: 200
  refresh_tau: 0.2
  start_step: 1000
  batch_size: 2048
  loss: l1
  weight: 1.0
  balance: fixed
  start_states: boundary       # MPC starts near the learned boundary (20% uniform)
  label_loss: hinge            # control labels as upper bounds, disturbance labels as lower bounds
