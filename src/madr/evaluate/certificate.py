"""A learned value's certificate from its run: ``verify_run`` certifies one closed loop
(``madr.evaluate.verify.certify``) and writes ``verify.json``, then the figure ``certified_volume.png``.

Errors are ``ValueError``s whose message starts with the parameter at fault (``n 120 is too small ...``,
``grid: ...``); another parameter a message names is in backquotes (``need `n` >= 4000``).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from madr.evaluate import scenario as S
from madr.evaluate import verify as Vf
from madr.files import json_text, write_json
from madr.learned import params_digest, require_learned_value
from madr.tables import markdown_table


@dataclass(frozen=True)
class Certificate:
    """What ``verify_run`` wrote: ``record`` (verify.json, with the level curve) in ``out``; ``title`` names the
    system, the checkpoint and the adversary."""

    out: Path
    title: str
    record: dict = field(repr=False)

    @property
    def certified(self) -> bool:
        return bool(self.record["certified"])

    def to_json(self) -> str:
        """The record without its level curve."""
        return json_text({k: v for k, v in self.record.items() if k != "curve"})

    def to_markdown(self) -> str:
        """The title, the table, the guarantee and where the files are."""
        m = self.record
        pct = lambda v: "-" if v is None else f"{100 * v:.2f}%"
        rows = [("certified", "yes" if m["certified"] else "NO"), ("delta", f"{m['delta']:.5g}"),
                ("violations k / samples N", f"{m['k']} / {m['n']:,} (allowed k <= {m['k_allowed']})"),
                ("epsilon (bound) / requested", f"{m['epsilon_hat']:.3g} / {m['epsilon']:g}"),
                ("beta (overall; per test)", f"{m['beta']:g}; {m['beta_per_test']:.3g}"),
                ("calibration violations", f"{m['calibration_violations']} / {m['n_calibration']:,}"),
                ("non-finite rollouts (counted as violations)", f"{m['nonfinite_rollouts']} of the {m['k']}"),
                ("box share, uncorrected V >= 0", f"{100 * m['uncorrected_volume']:.2f}%"),
                ("box share, certified V >= delta" if m["certified"] else "box share, V >= delta (NOT certified)",
                 f"{100 * m['certified_volume']:.2f}%")]
        if "grid" in m:
            rows += [(f"false-safe vs grid, {k}", f"{100 * m['grid'][k]['false_safe']:.3f}%")
                     for k in ("uncorrected", "certified")]
        if "truth" in m:
            t = m["truth"]
            where = f"whole box, {t['n']:,} samples" + ("" if t["exact"] else "; NOT exact truth: " + t["reason"])
            rows.append((f"truly safe share (V_grid > 0; {where})", pct(t["true_safe_share"])))
            rows += [(f"{k}: recovery / boundary recovery (0 < V_grid <= {t['band']:g}) / false-safe",
                      f"{pct(t[f'{k}_recovery'])} / {pct(t[f'{k}_boundary_recovery'])} / {pct(t[f'{k}_false_safe'])}")
                     for k in ("certified", "uncorrected")]
        rows.append(("rollouts / wall time", f"{m['rollouts']:,} / {m['wall_s']:.1f} s"))
        details = self.out / "verify.json"
        return "\n".join([self.title, markdown_table(("quantity", "value"), rows, "lr"), m["guarantee"],
                          f"figure {m['figure']}; details {details}" if m["figure"] else f"details {details}"])


def guarantee_text(m: dict) -> str:
    """The certificate record ``m``'s claim in words: what it covers and what it does not."""
    if m.get("objective", "avoid") == "avoid":
        fails = f"fails (l <= 0, or a non-finite state, at a step of {m['dt']:g} s within {m['tau']:g} s)"
    else:
        fails = (f"does not succeed ({m['objective']} success: {m['event']}, in steps of {m['dt']:g} s within "
                 f"{m['tau']:g} s; a non-finite state is a failure)")
    return (f"guarantee: with confidence 1 - {m['beta']:g} (over the {m['n']:,} certifying samples), a state drawn "
            f"uniformly from the certified set {{x in the sampling box : V(x, {m['tau']:g}) >= {m['delta']:.4g}}} "
            f"{fails} with probability at most "
            f"{m['epsilon_hat']:.3g}, in the closed loop '{m['policy']} (zero-order hold, RK4) vs "
            f"{m['adversary']}'. Not covered: other adversaries, other start "
            f"distributions, states outside the sampling box, times between steps."
            + (f" {m['nonfinite_rollouts']} of the {m['k']} violations are rollouts that went non-finite."
               if m.get("nonfinite_rollouts") else "")
            + (f" The value was refined on the closed loop's counterexamples drawn with seeds "
               f"{m['refinement']['training_seeds']}; this certificate draws with seed {m['seed']}, used by none."
               if m.get("refinement") else ""))


def check_settings(epsilon: float, beta: float, n: int, attempts: int = 3, policy: str = "gradient") -> None:
    """Refuse (``ValueError``) levels, counts and a player I with which no certificate can be given; nothing
    needs to be loaded for this."""
    S.check_levels(epsilon, beta)
    if attempts < 1:
        raise ValueError(f"attempts must be >= 1, got {attempts}")
    need = S.min_samples(epsilon, beta / attempts)
    if n < need:
        raise ValueError(f"n {n} is too small for any certificate at epsilon={epsilon:g}, beta={beta:g} "
                         f"({attempts} attempts): need `n` >= {need}")
    if policy not in Vf.POLICIES:
        raise ValueError(f"policy must be one of {', '.join(Vf.POLICIES)}, got {policy!r}")


def _checked(trained, run: str, seed, grid, tau):
    """(seed, tau) after the checks that need the run: the seed is fresh, the grid is of this game and holds
    ``tau``, the value is learned. Before any rollout."""
    from madr.refine import check_certificate_seed

    seed = check_certificate_seed(trained.meta, seed)
    if grid is not None:
        from madr.evaluate.brt import check_grid_matches

        try:
            check_grid_matches(trained.system, grid, trained.config.objective)
        except ValueError as exc:
            raise ValueError(f"grid: {exc}") from None
    require_learned_value(trained, "trained must be a learned value", run)
    horizon = trained.system.horizon
    tau = float(horizon if tau is None else tau)
    if not 0 < tau <= horizon + 1e-9:
        raise ValueError(f"tau must be in (0, {horizon:g}] seconds, got {tau}")
    if grid is not None:
        try:
            grid.tau_index(tau)
        except ValueError as exc:
            raise ValueError(f"grid: {exc}; pass `tau` or re-solve with `taus`") from None
    return seed, tau


def verify_run(trained, out: Path, *, run: str, epsilon: float = 1e-3, beta: float = 1e-10, n: int = 100_000,
               calibration: int | None = None, adversary: str = "value", policy: str = "gradient",
               tau: float | None = None, dt: float = 0.05, attempts: int = 3, chunk: int | None = None,
               seed: int | None = None, grid=None, truth_samples: int = 1_000_000, mpc_samples: int = 50,
               mpc_iterations: int = 5, mpc_horizon: int = 10, mpc_dt: float | None = None, progress: bool = True,
               warn: Callable[[str], None] | None = None) -> Certificate:
    """Certify ``trained``'s closed loop, player I ``policy`` vs ``adversary`` (``verify.closed_loop``), at
    time-to-go ``tau`` (default the horizon); write ``out/verify.json``, then ``out/certified_volume.png``.

    ``run``: how the record names the run. ``calibration``: samples that choose delta (default ``n``).
    ``seed``: the certifying draw's (``refine.check_certificate_seed``). ``chunk``: rollouts per compiled call
    (default 10,000; 1,000 with an mpc player). ``mpc_dt``: default the run's ``mpc.dt``. ``grid``: a
    ``GridSolution`` of the same game: false-safe shares (``verify.grid_check``) and whole-box truth over
    ``truth_samples`` states (``truth.whole_box``). ``warn``: told when the figure cannot be written."""
    import jax.numpy as jnp

    from madr.plots import plot_certified_volume
    from madr.evaluate.figures import try_figure

    check_settings(epsilon, beta, n, attempts, policy)
    seed, tau = _checked(trained, run, seed, grid, tau)
    system = trained.system
    mpc_dt = float(trained.config.mpc.dt if mpc_dt is None else mpc_dt)
    mpc = dict(mpc_samples=mpc_samples, mpc_iterations=mpc_iterations, mpc_dt=mpc_dt, seed=seed)
    try:
        _, policy_text = Vf.value_control(trained, tau, policy, mpc_horizon_steps=mpc_horizon, **mpc)
    except ValueError as exc:
        raise ValueError(f"policy {policy}: {exc}") from None
    try:
        u, d, described = Vf.closed_loop(trained, adversary, tau, dt, mpc_horizon_steps=mpc_horizon, policy=policy,
                                         **mpc)
    except ValueError as exc:
        raise ValueError(f"adversary: {exc}") from None
    chunk = chunk or (1000 if "mpc" in (adversary, policy) else 10_000)
    value_batch = lambda xs: trained.model.batch_value(trained.params, xs, jnp.full(xs.shape[0], tau, xs.dtype))
    m = Vf.certify(system, value_batch, u, d, epsilon=epsilon, beta=beta, n=n, n_cal=calibration, tau=tau, dt=dt,
                   chunk=chunk, attempts=attempts, seed=seed, progress=progress, objective=trained.config.objective)
    m.update(adversary=described, policy=policy_text, run=str(run), seed=seed)
    if trained.meta.get("refine"):
        from madr.refine import used_seeds

        ref = trained.meta["refine"]
        m["refinement"] = {"source": ref["source"], "rounds": len(ref["history"]) - 1,
                           "selected_round": ref.get("selected_round"), "training_seeds": used_seeds(ref),
                           "certificate_seed": seed, "fresh": seed not in used_seeds(ref)}
    if grid is not None:
        m.update(_grid_record(trained, grid, tau, m["delta"], truth_samples, seed))
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    m["guarantee"] = guarantee_text(m)
    m["step"] = int(trained.step)  # the checkpoint certified: madr export includes the certificate only for it
    m["params_sha256"] = params_digest(trained.params)  # ... and only for these parameters
    m["figure"] = str(out / "certified_volume.png")
    write_json(out / "verify.json", m)  # the result first: a figure that fails loses nothing
    if try_figure(plot_certified_volume, m, out / "certified_volume.png",
                  f"{system.name}: certified volume vs delta, adversary {adversary}", warn=warn) is None:
        m["figure"] = None
        write_json(out / "verify.json", m)
    return Certificate(out, f"{system.name} ({trained.config.method}, step {trained.step}), adversary: {described}", m)


def _grid_record(trained, grid, tau: float, delta: float, truth_samples: int, seed: int) -> dict:
    """``grid`` (false-safe shares of the uncorrected and certified sets) and ``truth`` (whole-box) entries."""
    from madr.evaluate.truth import whole_box

    keys = ("region", "false_safe", "false_unsafe", "iou", "learned_unsafe_volume", "grid_unsafe_volume")
    try:
        checks = Vf.grid_check(trained, grid, tau, delta)
        return {"grid": {k: {key: v[key] for key in keys} for k, v in checks.items()},
                "truth": whole_box(trained, grid, tau, delta, n=truth_samples, seed=seed)}
    except ValueError as exc:
        raise ValueError(f"grid: {exc}") from None
