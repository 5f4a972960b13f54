"""Figures: zero-level sets of learned values against grid ground truth."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from madr.evaluate.brt import dubins_slice_states  # noqa: E402
from madr.grid import GridSolution, lifted_value  # noqa: E402


def plot_brt(trained, grid: GridSolution, out_dir: str | Path, taus=None, headings=(0.0, np.pi / 2, np.pi, -np.pi / 2),
             n: int = 161) -> list[Path]:
    """One PNG per stored time: panels over relative heading psi (Dubins) or one 2D panel (2D systems).

    Learned zero level in red, grid in black; the shaded region is unsafe on the grid.
    """
    import jax.numpy as jnp

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    taus = [t for t in (taus if taus is not None else grid.taus[1:]) if t <= trained.system.horizon + 1e-9]
    lifted = grid.settings.get("lifted_from")
    written = []
    for tau in taus:
        k = int(np.argmin(np.abs(grid.taus - tau)))
        if lifted:
            panels = headings
            fig, axes = plt.subplots(1, len(panels), figsize=(4.2 * len(panels), 4.2), squeeze=False)
            for ax, psi in zip(axes[0], panels):
                x6, _ = dubins_slice_states(n, 1, extent=1.5)
                x6[:, 5] = psi  # evader heading 0, so the pursuer's heading is the relative heading
                vl = np.asarray(trained.value(x6, jnp.full(len(x6), tau))).reshape(n, n)
                vg = np.asarray(lifted_value(grid, x6, k)).reshape(n, n)
                xr = np.linspace(-1.5, 1.5, n)
                _panel(ax, xr, xr, vl, vg, f"psi = {np.degrees(psi):.0f} deg", "x_r (m), pursuer ahead of evader",
                       "y_r (m)")
        else:
            system = trained.system
            if system.state_dim != 2:
                raise ValueError(f"BRT plots cover Dubins slices and 2D systems; {system.name} is {system.state_dim}D")
            a0, a1 = grid.axes
            X, Y = np.meshgrid(np.linspace(a0[0], a0[-1], n), np.linspace(a1[0], a1[-1], n), indexing="ij")
            xs = np.stack([X.ravel(), Y.ravel()], -1).astype(np.float32)
            vl = np.asarray(trained.value(xs, jnp.full(len(xs), tau))).reshape(n, n)
            vg = np.asarray(grid.interpolate(xs, k)).reshape(n, n)
            fig, axes = plt.subplots(1, 1, figsize=(5, 4.5), squeeze=False)
            _panel(axes[0][0], X[:, 0], Y[0], vl, vg, system.name, system.state_names[0], system.state_names[1])
        fig.suptitle(f"{trained.system.name}: zero level sets at time-to-go {grid.taus[k]:.2f} s "
                     f"(learned step {trained.step})")
        fig.tight_layout()
        path = out_dir / f"brt_tau{grid.taus[k]:.2f}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)
    return written


def _panel(ax, xs, ys, vl, vg, title, xlabel, ylabel):
    ax.contourf(xs, ys, vg.T, levels=[vg.min() - 1, 0], colors=["#dddddd"])
    ax.contour(xs, ys, vg.T, levels=[0], colors="k", linewidths=2)
    ax.contour(xs, ys, vl.T, levels=[0], colors="tab:red", linewidths=1.5, linestyles="--")
    ax.plot([], [], "k-", lw=2, label="grid (DP) V = 0")
    ax.plot([], [], "--", color="tab:red", lw=1.5, label="learned V = 0")
    ax.fill_between([], [], color="#dddddd", label="grid unsafe")
    ax.set_aspect("equal")
    ax.set_title(title)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.legend(loc="lower left", fontsize=7)
