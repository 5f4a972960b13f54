"""Why states a Dubins value calls safe fail in its own closed loop: the value's sign or its policy?

    .venv/bin/python benchmarks/verify_failures.py RUN_DIR --grid runs/grid_dubins_101.npz [--n 20000] [--seed 1]

Draws ``--n`` states uniformly from ``{V(x, T) >= 0}`` (the distribution ``madr verify`` calibrates on) and
plays, for T seconds at dt = 0.05 s (RK4, zero-order hold), the value's evader (``u*`` from grad V at the
remaining time-to-go) against the value's pursuer (``d*``), as ``madr verify --adversary value`` does. Each
failure is split by what failed (capture or wall) and by whether the state is truly safe:

* *interior* starts, evader at least ``speed x T`` (1.5 m) from every wall, cannot reach a wall in time, so
  the wall-free grid value decides their sign exactly: ``V_grid > 0`` there means safe under optimal play,
  and a failure from such a start is the closed-loop policy's, not the value's;
* other starts are near a wall, where the wall-free grid does not know the true value.

The same starts are replayed with a one-step minimax lookahead evader (hold each of u in {-max, 0, +max}
for h seconds against each extreme d, keep the u whose worst next value is largest), a policy that does
not read the gradient's sign, to see how much of the failure is the bang-bang gradient policy's.
"""
from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from madr.evaluate.verify import closed_loop, sample_level_set, value_control
from madr.grid import GridSolution, lifted_value
from madr.policies import LOOKAHEAD_HOLD
from madr.simulate import simulate
from madr.training import load_value


def failure_kinds(system, xs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(B,) bools from recorded games xs (steps + 1, B, 6): reached capture, reached a wall."""
    cap = np.linalg.norm(xs[..., 0:2] - xs[..., 3:5], axis=-1) - system.capture_radius
    wall = np.asarray(jax.vmap(jax.vmap(lambda x: system.arena_distance(system.split(x)[0])))(jnp.asarray(xs)))
    return cap.min(0) <= 0, wall.min(0) <= 0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run")
    ap.add_argument("--grid", required=True, help="the wall-free relative grid (madr grid dubins6d)")
    ap.add_argument("--n", type=int, default=20_000)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--dt", type=float, default=0.05)
    ap.add_argument("--hold", type=float, default=LOOKAHEAD_HOLD, help="the lookahead evader's hold (s)")
    ap.add_argument("--out", default="benchmarks/verify/failures_dubins.json")
    args = ap.parse_args()

    t0 = time.perf_counter()
    tr = load_value(args.run)
    s, T = tr.system, tr.system.horizon
    value_batch = jax.jit(jax.vmap(lambda x: tr.model.value(tr.params, x, jnp.asarray(T, x.dtype))))
    xs, _ = sample_level_set(s, value_batch, 0.0, args.n, jax.random.PRNGKey(args.seed))
    xs = np.asarray(xs)
    u, d, _ = closed_loop(tr, "value", T, args.dt)
    res = simulate(s, u, d, jnp.asarray(xs), T, args.dt, record=True)
    fail = np.isfinite(res.failure_time)
    captured, walled = failure_kinds(s, np.asarray(res.xs))
    grid = GridSolution.load(args.grid)
    v_grid = np.asarray(lifted_value(grid, jnp.asarray(xs), -1, s))
    wall0 = np.asarray(jax.vmap(lambda x: s.arena_distance(s.split(x)[0]))(jnp.asarray(xs)))
    interior = wall0 >= s.evader_speed * T
    look = simulate(s, value_control(tr, T, "lookahead", args.hold)[0], d, jnp.asarray(xs), T, args.dt)
    look_fail = np.isfinite(look.failure_time)

    share = lambda m: float(m.mean())
    inner_safe = interior & (v_grid > 0)
    out = {"run": args.run, "grid": args.grid, "n": args.n, "seed": args.seed, "dt": args.dt, "hold": args.hold,
           "machine": f"{platform.machine()}, {jax.device_count()} {jax.default_backend()} device(s)",
           "fail": share(fail), "fail_capture": share(fail & captured), "fail_wall": share(fail & walled),
           "interior": share(interior), "interior_grid_unsafe": share(interior & (v_grid <= 0)),
           "fail_interior": share(fail & interior),
           "fail_interior_grid_safe": share(fail & inner_safe),
           "fail_interior_grid_unsafe": share(fail & interior & (v_grid <= 0)),
           "fail_near_wall": share(fail & ~interior),
           "lookahead_fail": share(look_fail), "lookahead_fail_interior_grid_safe": share(look_fail & inner_safe),
           "lookahead_fail_near_wall": share(look_fail & ~interior),
           "wall_s": time.perf_counter() - t0}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=2) + "\n")
    pct = lambda k: f"{100 * out[k]:.2f}%"
    print(f"{args.run}: {args.n} states from V(x, {T:g}) >= 0, value evader vs value d*, dt {args.dt:g} s")
    print("| share of the starts | gradient evader | lookahead evader |\n|---|---:|---:|")
    print(f"| fail (any) | {pct('fail')} | {pct('lookahead_fail')} |")
    print(f"| fail, interior start, V_grid > 0 (truly safe: the policy's failure) | {pct('fail_interior_grid_safe')} | "
          f"{pct('lookahead_fail_interior_grid_safe')} |")
    print(f"| fail, interior start, V_grid <= 0 (the value's false safe) | {pct('fail_interior_grid_unsafe')} | - |")
    print(f"| fail, start near a wall (true sign unknown) | {pct('fail_near_wall')} | {pct('lookahead_fail_near_wall')} |")
    print(f"capture {pct('fail_capture')}, wall {pct('fail_wall')} (a game can do both); interior starts "
          f"{pct('interior')}, of the box's V >= 0 states; wall {out['wall_s']:.0f} s; {args.out}")


if __name__ == "__main__":
    main()
