# The paper's sizes (Table I, section IV-B): 3 x 512 sine network, 65,536
# points per step, Adam lr 2e-5, 150,000 steps. The paper does not give the
# curriculum length; we grow tau_max to T over the first 100,000 steps.
# MPC (methods mpc and madr; section IV-B): dt 0.02 s, K = 10, N = 100,
# H_R = 0.2 s (10 steps, then the value as cost to go), 20,000 start states
# per dataset (Table I). First dataset after 10,000 steps (not given).
system: dubins6d
objective: avoid
method: vanilla
model: {width: 512, depth: 3, omega0: 30.0, bc_scale: 1.0}
train:
  steps: 150000
  batch_size: 65536
  lr: 2.0e-5
  lr_decay: none
  curriculum_steps: 100000
  pde_loss: l1
  seed: 0
  checkpoint_every: 2000
  log_every: 100
mpc:
  samples: 100
  iterations: 10
  horizon_steps: 10
  dt: 0.02
  integrator: rk4
  mode: sbmpc
  dataset_size: 20000
  chunk: 100
  refresh_tau: 0.2
  start_step: 10000
  batch_size: 16384
  loss: l1
  weight: 1.0
  balance: fixed
# ISAACS baseline (--method isaacs): 50,000 rounds of 64 environments x 8
# steps and 8 updates = 25.6 M environment steps, 400,000 updates; the
# discount anneals every 15,000 rounds. Not run on this project's CPU.
isaacs: {rounds: 50000, envs: 64, env_steps: 8, updates: 8, dt: 0.05, episode_steps: 100, warmup_rounds: 100,
         batch_size: 256, buffer_size: 1000000, gamma_anneal_every: 15000, eval_every: 1000, leaderboard_size: 4,
         checkpoint_every: 1000}
