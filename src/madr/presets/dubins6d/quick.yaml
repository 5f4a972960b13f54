# CPU-sized: 3 x 128 network, 4,096 points per step, 6,000 steps (about
# 5 minutes on 2 cores). A higher learning rate than the paper's compensates
# for 25x fewer steps, and omega0 = 10 (paper: 30) for the short budget: at
# 30 the quick run's unsafe set on the paper's slice was 2.2% against the
# grid's 7.1% (safe-set IOU 0.950); at 10 it is 8.1% (IOU 0.970).
system: dubins6d
objective: avoid
method: vanilla
model: {width: 128, depth: 3, omega0: 10.0, bc_scale: 1.0}
train:
  steps: 6000
  batch_size: 4096
  lr: 1.0e-4
  lr_decay: cosine
  lr_final_fraction: 0.1
  curriculum_steps: 5000
  pde_loss: l1
  seed: 0
  checkpoint_every: 500
  log_every: 50
# MPC supervision for --method mpc / madr, CPU-sized: 400 start states per
# dataset, N = 50, K = 5, H = 10 steps of 0.05 s, refreshed every 0.2 s of
# curriculum time from step 500.
mpc:
  samples: 50
  iterations: 5
  horizon_steps: 10
  dt: 0.05
  integrator: rk4
  mode: sbmpc
  dataset_size: 400
  chunk: 200
  refresh_tau: 0.2
  start_step: 500
  batch_size: 2048
  loss: l1
  weight: 1.0
  balance: fixed
# ISAACS baseline (--method isaacs), CPU-sized: 64 environments x 8 RK4 steps
# of 0.05 s and 8 updates (batch 256) per round, 3,000 rounds = 1.5 M
# environment steps and 23,840 updates (about 4-5 min on 2 cores; see
# benchmarks/isaacs.py); discount 0.9 -> 0.99 -> 0.999 every 1,000 rounds,
# leaderboards of 4 re-ranked every 250 rounds.
isaacs: {rounds: 3000, envs: 64, env_steps: 8, updates: 8, dt: 0.05, episode_steps: 100, warmup_rounds: 20,
         batch_size: 256, gamma_anneal_every: 1000, eval_every: 250, leaderboard_size: 4, checkpoint_every: 500}
