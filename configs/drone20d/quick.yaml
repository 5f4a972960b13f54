# CPU-sized: 3 x 128, 4,096 points, 6,000 steps; MPC as in the quadrotor quick preset.
system: drone20d
model: {width: 128, depth: 3, omega0: 10.0}
train: {steps: 6000, batch_size: 4096, lr: 1.0e-4, lr_decay: cosine, curriculum_steps: 5000,
        checkpoint_every: 500, log_every: 50}
mpc: {samples: 50, iterations: 5, horizon_steps: 10, dt: 0.02, dataset_size: 400, chunk: 200,
      refresh_tau: 0.2, start_step: 500, batch_size: 2048}
