"""Figures: BRT slices (learned vs grid), capture-rate heatmaps, game trajectories, cost-error histograms."""
from __future__ import annotations

from pathlib import Path

import matplotlib
import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Rectangle

from madr.files import save_figure
from madr.grid import GridSolution, lifted_value


def _subplots(*args, figsize=None, **kwargs):
    """``(Figure, axes)`` like ``pyplot.subplots``, without pyplot: no backend is chosen and no global figure
    state is touched, so importing or using madr never changes a notebook's backend."""
    fig = Figure(figsize=figsize)
    return fig, fig.subplots(*args, **kwargs)


def plot_brt(trained, grid: GridSolution, out_dir: str | Path, taus=None, n: int = 161,
             certificate: dict | None = None) -> list[Path]:
    """One PNG per stored time, one panel per 2D slice the system declares (``brt_panels``: relative
    heading psi for Dubins, the whole box for 2D systems). Learned zero level in red, grid in black; the
    shaded region is where the grid's V <= 0 (unsafe, for the avoid objective). ``certificate`` (a ``verify.json``
    of this checkpoint: ``delta``, ``tau``, ``epsilon``, ``beta``) adds its certified level ``V = delta`` in blue at
    its time-to-go. A run and a grid of different games are refused."""
    import jax.numpy as jnp

    from madr.evaluate.brt import check_grid_matches

    system = trained.system
    check_grid_matches(system, grid, trained.config.objective)
    panels = system.brt_panels(n)
    if not panels:
        raise ValueError(f"{system.name} ({system.state_dim}D) declares no 2D slices for BRT figures (brt_panels)")
    k_certified = None
    if certificate is not None:
        try:
            k_certified = grid.tau_index(float(certificate["tau"]))
        except ValueError as exc:
            raise ValueError(f"certificate: {exc}") from None
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    taus = [t for t in (taus if taus is not None else grid.taus[1:]) if t <= system.horizon + 1e-9]
    written = []
    for tau in taus:
        k = int(np.argmin(np.abs(grid.taus - tau)))
        fig, axes = _subplots(1, len(panels), figsize=(4.2 * len(panels), 4.2) if len(panels) > 1 else (5, 4.5),
                                 squeeze=False)
        for ax, pn in zip(axes[0], panels):
            shape = (len(pn.xs), len(pn.ys))
            vl = np.asarray(trained.value(pn.states, jnp.full(len(pn.states), tau))).reshape(shape)
            vg = np.asarray(lifted_value(grid, pn.states, k, system)).reshape(shape)
            _panel(ax, pn.xs, pn.ys, vl, vg, pn.title, pn.xlabel, pn.ylabel,
                   "grid unsafe" if trained.config.objective == "avoid" else "grid V <= 0 (player I cannot win)")
            if k == k_certified:
                _certified_level(ax, pn.xs, pn.ys, vl, certificate)
        fig.suptitle(f"{system.name}: zero level sets at time-to-go {grid.taus[k]:.2f} s "
                     f"(learned step {trained.step})", fontsize=9 if len(panels) == 1 else None)
        fig.tight_layout()
        path = out_dir / f"brt_tau{grid.taus[k]:.2f}.png"
        save_figure(fig, path, dpi=110)
        written.append(path)
    return written


def _panel(ax, xs, ys, vl, vg, title, xlabel, ylabel, shaded: str = "grid unsafe"):
    ax.contourf(xs, ys, vg.T, levels=[vg.min() - 1, 0], colors=["#dddddd"])
    ax.contour(xs, ys, vg.T, levels=[0], colors="k", linewidths=2)
    ax.contour(xs, ys, vl.T, levels=[0], colors="tab:red", linewidths=1.5, linestyles="--")
    ax.plot([], [], "k-", lw=2, label="grid (DP) V = 0")
    ax.plot([], [], "--", color="tab:red", lw=1.5, label="learned V = 0")
    ax.fill_between([], [], color="#dddddd", label=shaded)
    ax.set_aspect("equal")
    ax.set_title(title)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.legend(loc="lower left", fontsize=7)


def _certified_level(ax, xs, ys, vl, cert: dict) -> None:
    """The certificate's level ``V = delta`` (its set ``V >= delta`` inside), in the panel's legend."""
    delta = float(cert["delta"])
    if vl.min() < delta < vl.max():
        ax.contour(xs, ys, vl.T, levels=[delta], colors="tab:blue", linewidths=1.5)
    ax.plot([], [], "-", color="tab:blue", lw=1.5,
            label=f"certified V = {delta:.3g} (eps {cert['epsilon']:g}, beta {cert['beta']:g})")
    ax.legend(loc="lower left", fontsize=7)


def plot_heatmap(table: dict, path: Path, title: str = "") -> Path:
    """Capture rates: blue = evader stronger (low), red = pursuer stronger (high)."""
    rows = list(table["capture_rate"])
    cols = list(next(iter(table["capture_rate"].values())))
    a = np.array([[table["capture_rate"][r][c] for c in cols] for r in rows])
    fig, ax = _subplots(figsize=(1.3 * len(cols) + 2.5, 0.8 * len(rows) + 1.8))
    im = ax.imshow(a, cmap="coolwarm", vmin=0, vmax=100)
    for i in range(len(rows)):
        for j in range(len(cols)):
            ax.text(j, i, f"{a[i, j]:.0f}", ha="center", va="center", fontsize=11)
    ax.set_xticks(range(len(cols)), cols)
    ax.set_yticks(range(len(rows)), rows)
    ax.set_xlabel("pursuer")
    ax.set_ylabel("evader")
    ax.set_title(title or f"capture rate (%), n = {table['n']}, {table['duration']:g} s")
    fig.colorbar(im, ax=ax, label="capture rate % (blue: evader stronger, red: pursuer stronger)")
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    return path


def check_game_figure(system) -> None:
    """One-line ``ValueError`` unless ``system`` is a pursuit-evasion game (an evader and a pursuer with
    positions), the only kind whose paths ``plot_games`` can draw."""
    if not (hasattr(system, "evader") and hasattr(system, "pursuer")):
        raise ValueError(f"game figures need a pursuit-evasion game with an evader and a pursuer; {system.name} is "
                         f"not one")


def plot_games(results: dict, system, path: Path, n_show: int = 3) -> Path:
    """Both players' paths for the first few initial states, one panel per pairing; captures marked. Needs a
    pursuit-evasion game (``check_game_figure``)."""
    check_game_figure(system)
    pairs = list(results)
    evs = sorted({e for e, _ in pairs}, key=[e for e, _ in pairs].index)
    pus = sorted({p for _, p in pairs}, key=[p for _, p in pairs].index)
    fig, axes = _subplots(len(evs), len(pus), figsize=(3.6 * len(pus), 2.8 * len(evs)), squeeze=False)
    colors = matplotlib.colormaps["tab10"].colors
    ex, ey = system.evader.position_dims[:2]
    px, py = (system.evader.state_dim + i for i in system.pursuer.position_dims[:2])
    for (e, p), res in results.items():
        ax = axes[evs.index(e)][pus.index(p)]
        for i in range(min(n_show, res.xs.shape[1])):
            steps = res.xs.shape[0]
            stop = steps if not np.isfinite(res.failure_time[i]) else int(round(res.failure_time[i] / res.dt)) + 1
            tr = res.xs[:stop, i]
            ax.plot(tr[:, ex], tr[:, ey], "-", color=colors[i], lw=1.5)
            ax.plot(tr[:, px], tr[:, py], "--", color=colors[i], lw=1.0)
            ax.plot(tr[0, ex], tr[0, ey], "o", color=colors[i], ms=4)
            ax.plot(tr[0, px], tr[0, py], "s", color=colors[i], ms=4)
            if np.isfinite(res.failure_time[i]):
                ax.plot(tr[-1, ex], tr[-1, ey], "x", color="k", ms=8, mew=2)
        if getattr(system, "arena", None) is not None:
            (lo, hi) = system.arena
            ax.add_patch(Rectangle(lo[:2], hi[0] - lo[0], hi[1] - lo[1], fill=False, color="0.5"))
        ax.set_aspect("equal")
        ax.set_title(f"evader {e} vs pursuer {p}", fontsize=9)
    fig.suptitle("top view (x, y): solid evader (o start), dashed pursuer (s start), x: capture")
    fig.tight_layout()
    save_figure(fig, path, dpi=100)
    return path


def plot_cost_error(errors: np.ndarray, path: Path, title: str) -> Path:
    fig, ax = _subplots(figsize=(6, 4))
    ax.hist(errors, bins=100, color="tab:blue", alpha=0.8)
    ax.axvline(0.0, color="tab:red", lw=1.5, label="actual = predicted")
    ax.set_xlabel("actual min l along the rollout - predicted V(x0, T)")
    ax.set_ylabel("rollouts")
    ax.set_title(title)
    ax.legend()
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    return path


def read_metrics(run_dir: Path) -> tuple[list[dict], list[dict]]:
    """A run's ``metrics.jsonl`` as (logged rows, events); lines cut short by a kill are skipped."""
    from madr.training.writers import read_records

    rows, events = [], []
    for rec in read_records(Path(run_dir) / "metrics.jsonl"):
        if not isinstance(rec.get("step"), (int, float)):
            continue  # not a metrics record (edited by hand)
        (events if "event" in rec else rows).append(rec)
    return rows, events


def plot_training(run_dir: str | Path, path: Path) -> Path:
    """Training curves of any run. Value methods: losses (PDE, MPC) and the curriculum's tau_max against steps.
    ISAACS: critic loss, the best leaderboard controller's safe rate and the discount against rounds."""
    rows, events = read_metrics(run_dir)
    if not rows:
        raise ValueError(f"{run_dir}: metrics.jsonl has no logged steps yet")
    step = np.array([r["step"] for r in rows])
    col = lambda k: np.array([r.get(k, np.nan) for r in rows], float)
    fig, axes = _subplots(1, 3, figsize=(15, 3.8))
    isaacs = "critic_loss" in rows[-1] or "fail_rate" in rows[-1]
    if isaacs:
        axes[0].semilogy(step, col("critic_loss"), label="critic (TD) loss")
        axes[0].set_title("critic loss")
        board = [e for e in events if e.get("event") == "leaderboard"]
        if board:
            axes[1].plot([e["step"] for e in board], [100 * max(e["board_ctrl_safe_rate"]) for e in board], "o-",
                         label="best controller vs disturbance board")
            axes[1].plot([e["step"] for e in board], [100 * e["ctrl_scores"][-1] for e in board], "x--",
                         label="current controller")
        axes[1].set_ylabel("safe rate (%)")
        axes[1].set_title("leaderboard (safe-rate matrix)")
        axes[2].plot(step, 1.0 - col("gamma"), label="1 - gamma (discount)")
        axes[2].plot(step, col("alpha_ctrl"), label="alpha (controller)")
        axes[2].plot(step, col("alpha_dstb"), label="alpha (disturbance)")
        axes[2].set_yscale("log")
        axes[2].set_title("discount and temperatures")
        xlabel = "round"
    else:
        axes[0].semilogy(step, col("loss"), label="total")
        axes[0].semilogy(step, col("pde_loss"), label="PDE")
        if np.isfinite(col("mpc_loss")).any():
            axes[0].semilogy(step, col("mpc_loss"), label="MPC")
        axes[0].set_title("loss")
        axes[1].plot(step, col("tau_max"), label="curriculum tau_max (s)")
        for e in events:
            if e.get("event") == "dataset":
                axes[1].axvline(e["step"], color="0.8", lw=0.8)
        axes[1].set_title("curriculum (grey: MPC datasets)")
        axes[2].plot(step, col("wall_s"), label="wall (s)")
        axes[2].set_title("wall time")
        xlabel = "step"
    for ax in axes:
        ax.set_xlabel(xlabel)
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
    fig.suptitle(str(run_dir))
    fig.tight_layout()
    save_figure(fig, path, dpi=100)
    return path


def plot_certified_volume(result: dict, path: Path, title: str = "") -> Path:
    """Share of the sampling box with V >= delta against delta (``madr verify``), the calibration violation
    rate among states above each level, and the certified level."""
    c = result["curve"]
    fig, ax = _subplots(figsize=(6.4, 4.2))
    ax.plot(c["delta"], 100 * np.asarray(c["volume"]), color="tab:blue", label="box share with V >= delta")
    ax.axvline(result["delta"], color="tab:green" if result["certified"] else "tab:red", lw=1.5,
               label=f"delta = {result['delta']:.4g} ({'certified' if result['certified'] else 'not certified'})")
    ax.axhline(100 * result["certified_volume"], color="tab:green", lw=0.8, ls=":")
    ax.set_xlabel("level delta (value units)")
    ax.set_ylabel("share of the sampling box (%)", color="tab:blue")
    ax2 = ax.twinx()
    ax2.semilogy(c["delta"], np.maximum(np.asarray(c["calibration_rate"]), 1e-7), color="tab:orange",
                 label="calibration violation rate")
    ax2.axhline(result["epsilon"], color="tab:orange", lw=0.8, ls="--", label=f"epsilon = {result['epsilon']:g}")
    ax2.set_ylabel("violation rate among V >= delta (floor 1e-7)", color="tab:orange")
    lines = ax.get_legend_handles_labels()
    lines2 = ax2.get_legend_handles_labels()
    ax.legend(lines[0] + lines2[0], lines[1] + lines2[1], fontsize=8, loc="upper right")
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    return path


def plot_refinement(state: dict, path: Path, title: str = "") -> Path:
    """Per refinement round (``madr refine``'s ``refine.json``): the estimated certified and uncorrected shares
    of the box, the calibration failure rate, and, where a grid was given, boundary recovery and false-safe."""
    h = state["history"]
    r = np.arange(len(h))
    fig, (a, b) = _subplots(1, 2, figsize=(10, 3.8))
    a.plot(r, [100 * x["certified_share"] for x in h], "o-", color="tab:green", label="certified share (estimate)")
    a.plot(r, [100 * x["uncorrected_share"] for x in h], "s--", color="tab:blue", label="uncorrected share (V >= 0)")
    truth = [x.get("truth") or {} for x in h]
    if any(t.get("boundary_recovery") is not None for t in truth):
        a.plot(r, [100 * t["boundary_recovery"] if t.get("boundary_recovery") is not None else np.nan
                   for t in truth], "^-", color="tab:purple", label="boundary recovery vs grid")
    sel = state.get("selected_round")
    if sel is not None:
        a.axvline(sel, color="0.5", lw=0.8, ls=":", label=f"kept: round {sel}")
    a.set_xlabel("round")
    a.set_ylabel("% of the sampling box")
    a.legend(fontsize=8)
    b.semilogy(r, [max(x["failure_rate"], 1e-6) for x in h], "o-", color="tab:orange",
               label="calibration failure rate (floor 1e-6)")
    if any(t.get("certified_false_safe") is not None for t in truth):
        b.semilogy(r, [max(t["certified_false_safe"], 1e-7) if t.get("certified_false_safe") is not None else np.nan
                       for t in truth], "^-", color="tab:red", label="certified false-safe vs grid (floor 1e-7)")
    b.set_xlabel("round")
    b.legend(fontsize=8)
    from matplotlib.ticker import MaxNLocator

    for ax in (a, b):
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    return path


def plot_filter_games(games: dict, task, adversary: str, path: Path, n_show: int = 4) -> Path:
    """Top view of a few games per controller against one adversary; red dots mark filter interventions."""
    ctrls = [c for (a, c) in games if a == adversary]
    fig, axes = _subplots(1, len(ctrls), figsize=(4.0 * len(ctrls), 3.6), squeeze=False)
    colors = matplotlib.colormaps["tab10"].colors
    for ax, c in zip(axes[0], ctrls):
        res, flags = games[(adversary, c)]
        pos = np.asarray(task.position(res.xs))
        opp = np.asarray(task.opponent_position(res.xs)) if task.opponent_position is not None else None
        for i in range(min(n_show, pos.shape[1])):
            stop = pos.shape[0] if not np.isfinite(res.failure_time[i]) else int(round(res.failure_time[i] / res.dt)) + 1
            ax.plot(pos[:stop, i, 0], pos[:stop, i, 1], "-", color=colors[i], lw=1.4)
            ax.plot(pos[0, i, 0], pos[0, i, 1], "o", color=colors[i], ms=4)
            if opp is not None:
                ax.plot(opp[:stop, i, 0], opp[:stop, i, 1], "--", color=colors[i], lw=0.9)
            if flags is not None:
                hit = np.flatnonzero(flags[:stop - 1, i]) if stop > 1 else np.array([], int)
                ax.plot(pos[hit, i, 0], pos[hit, i, 1], ".", color="tab:red", ms=3)
            if np.isfinite(res.failure_time[i]):
                ax.plot(pos[stop - 1, i, 0], pos[stop - 1, i, 1], "x", color="k", ms=8, mew=2)
        if "circle" in task.scene:
            x, y, r = task.scene["circle"]
            ax.add_patch(Circle((x, y), r, color="0.6"))
        if "rectangle" in task.scene:
            (lo, hi) = task.scene["rectangle"]
            ax.add_patch(Rectangle(lo[:2], hi[0] - lo[0], hi[1] - lo[1], fill=False, color="0.5"))
        ax.add_patch(Circle(tuple(task.goal[:2]), task.goal_radius, fill=False, color="tab:green", lw=1.5))
        ax.set_aspect("equal")
        ax.set_title(c, fontsize=9)
    fig.suptitle(f"{task.name} vs {adversary}: top view; red dots: filter intervened, x: failure, "
                 "green: goal" + (", dashed: opponent" if task.opponent_position is not None else ""), fontsize=9)
    fig.tight_layout()
    save_figure(fig, path, dpi=100)
    return path
