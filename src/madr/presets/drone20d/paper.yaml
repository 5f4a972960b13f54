# The paper's sizes (Table I): 3 x 512, 65,536 points, lr 2e-5, 250,000 steps,
# 30,000 MPC start states per dataset; MPC dt 0.02 s, K 10, N 100, H_R 0.2 s.
system: drone20d
model: {width: 512, depth: 3, omega0: 30.0}
train: {steps: 250000, batch_size: 65536, lr: 2.0e-5, curriculum_steps: 200000, checkpoint_every: 2000, log_every: 100}
mpc: {samples: 100, iterations: 10, horizon_steps: 10, dt: 0.02, dataset_size: 30000, chunk: 100,
      refresh_tau: 0.2, start_step: 20000, batch_size: 16384}
# ISAACS baseline (--method isaacs): 50,000 rounds of 64 environments x 8
# steps and 8 updates = 25.6 M environment steps, 400,000 updates; the
# discount anneals every 15,000 rounds. Not run on this project's CPU.
isaacs: {rounds: 50000, envs: 64, env_steps: 8, updates: 8, dt: 0.02, episode_steps: 100, warmup_rounds: 100,
         batch_size: 256, buffer_size: 1000000, gamma_anneal_every: 15000, eval_every: 1000, leaderboard_size: 4,
         checkpoint_every: 1000}
