"""ISAACS cost: environment steps and gradient updates per second, and what a preset's budget costs.

    .venv/bin/python benchmarks/isaacs.py [--systems dubins6d,quadrotor13d,drone20d] [--preset quick]
                                          [--repeats 5] [--threads N]

For each system, with the preset's ``isaacs`` section: the median wall time
of a collection-only round (``envs x env_steps`` RK4 steps with actor
sampling, replay writes and resets), of a full round (the same plus
``updates`` critic/actor/temperature updates, controller included), and of
one leaderboard ranking (the (k+1)^2 safe-rate matrix). Warm-up (compile)
excluded. The last column prices the preset: rounds x full round +
rankings (the controller updates every ctrl_every-th round, so this is an
upper bound by up to a third of the update time).
"""
from __future__ import annotations

import argparse
import os
import time


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--systems", default="dubins6d,quadrotor13d,drone20d")
    ap.add_argument("--preset", default="quick")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--threads", type=int)
    args = ap.parse_args()
    if args.threads:
        os.sched_setaffinity(0, set(sorted(os.sched_getaffinity(0))[: args.threads]))

    import jax
    import jax.numpy as jnp
    import numpy as np

    from madr.baselines import isaacs as I
    from madr.baselines.leaderboard import Leaderboard
    from madr.systems import make_system
    from madr.training.config import load_preset

    def timed(fn):
        jax.block_until_ready(fn())
        ts = []
        for _ in range(args.repeats):
            t = time.perf_counter()
            jax.block_until_ready(fn())
            ts.append(time.perf_counter() - t)
        return float(np.median(ts))

    print(f"backend {jax.default_backend()}, {len(os.sched_getaffinity(0))} CPU threads, preset {args.preset}")
    print("| system | envs x steps | updates x batch | collect round (s) | env steps/s | full round (s) | "
          "updates/s | ranking (s) | preset: rounds | preset est. (min) |")
    print("|---|---|---|---:|---:|---:|---:|---:|---:|---:|")
    for name in args.systems.split(","):
        cfg = load_preset(name, args.preset)
        ic = cfg.isaacs
        system = make_system(cfg.system, **cfg.system_params)
        nets = I.ISAACSNets(system, ic)
        learner = nets.init(jax.random.PRNGKey(0))
        opt = I._opt_init(I._optimizers(ic), learner)
        board = Leaderboard(learner["dstb"], ic.leaderboard_size)
        pool, _ = board.pool(learner["dstb"])
        pool = jax.tree_util.tree_map(jnp.asarray, pool)
        filled = jnp.asarray(board.filled)
        buf = I.empty_buffer(system, ic.buffer_size)
        env = I.reset_envs(system, jax.random.PRNGKey(1), ic.envs, filled, ic.current_dstb_prob)
        round_fn = I.make_round(nets, ic)
        g = jnp.asarray(0.9, jnp.float32)
        # fill the buffer a little so updates sample real transitions
        for r in range(4):
            _, _, buf, env, _ = round_fn(learner, opt, buf, env, pool, filled, jax.random.PRNGKey(r), g,
                                         explore=True, update=False)
        key = jax.random.PRNGKey(9)
        t_collect = timed(lambda: round_fn(learner, opt, buf, env, pool, filled, key, g, explore=False,
                                           update=False))
        t_full = timed(lambda: round_fn(learner, opt, buf, env, pool, filled, key, g, explore=False,
                                        update=True, ctrl=True))
        steps = ic.eval_steps or max(1, round(system.horizon / ic.dt))
        matrix = I.make_safe_rate_matrix(nets, steps, ic.dt)
        x_eval = jnp.asarray(I.eval_states(system, ic.eval_states, 0))
        cpool, _ = Leaderboard(learner["ctrl"], ic.leaderboard_size).pool(learner["ctrl"])
        t_rank = timed(lambda: matrix(cpool, pool, x_eval))
        env_steps = ic.envs * ic.env_steps
        t_upd = max(t_full - t_collect, 1e-9)
        n_rank = ic.rounds // ic.eval_every
        est = (ic.rounds * t_full + n_rank * t_rank) / 60
        print(f"| {name} | {ic.envs} x {ic.env_steps} | {ic.updates} x {ic.batch_size} | {t_collect:.4f} | "
              f"{env_steps / t_collect:,.0f} | {t_full:.4f} | {ic.updates / t_upd:,.0f} | {t_rank:.3f} | "
              f"{ic.rounds:,} | {est:.1f} |", flush=True)


if __name__ == "__main__":
    main()
