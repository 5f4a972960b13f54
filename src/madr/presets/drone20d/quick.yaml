# CPU-sized: 3 x 128, 4,096 points, 6,000 steps; MPC as in the quadrotor quick preset.
system: drone20d
model: {width: 128, depth: 3, omega0: 10.0}
train: {steps: 6000, batch_size: 4096, lr: 1.0e-4, lr_decay: cosine, curriculum_steps: 5000,
        checkpoint_every: 500, log_every: 50}
mpc: {samples: 50, iterations: 5, horizon_steps: 10, dt: 0.02, dataset_size: 400, chunk: 200,
      refresh_tau: 0.2, start_step: 500, batch_size: 2048}
# ISAACS baseline (--method isaacs), CPU-sized: 64 environments x 8 RK4 steps
# of 0.02 s and 8 updates (batch 256) per round, 3,000 rounds = 1.5 M
# environment steps and 23,840 updates (about 4-5 min on 2 cores; see
# benchmarks/isaacs.py); discount 0.9 -> 0.99 -> 0.999 every 1,000 rounds,
# leaderboards of 4 re-ranked every 250 rounds.
isaacs: {rounds: 3000, envs: 64, env_steps: 8, updates: 8, dt: 0.02, episode_steps: 100, warmup_rounds: 20,
         batch_size: 256, gamma_anneal_every: 1000, eval_every: 250, leaderboard_size: 4, checkpoint_every: 500}
