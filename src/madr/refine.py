"""Counterexample-guided refinement of a learned value against the closed loop a certificate names.

A value's certificate (``madr.evaluate.verify``) is about one closed loop: player I plays a controller built
on the value (``gradient``, ``lookahead`` or ``online-mpc``), player II the named adversary, zero-order hold
over ``dt``, for ``tau = T`` seconds. Refinement trains the value where that closed loop proves it wrong.
Round ``r`` (``r = 0, 1, ..``):

1. **calibration**: ``calibration`` states uniform in ``{x in box : V(x, T) >= 0}`` (seed
   ``round_seed(train.seed, r)``) are rolled out in the closed loop. A rollout whose payoff under the run's
   objective is ``<= 0`` (or that goes non-finite) is a *counterexample*: its start was called won and is not,
   in this loop (avoid: it reaches ``l <= 0``; reach-avoid: it does not enter the target ``g < 0`` within
   ``T`` without touching ``l <= 0`` first; reach: it does not enter the target; the event ``madr verify``
   certifies, ``madr.objectives``). The level ``delta``
   a certificate at (``epsilon``, ``beta``, ``n``) would start from is chosen from these rollouts exactly as
   ``verify.certify`` chooses it, and the *estimated certified share* = share of a fixed box sample with
   ``V >= delta`` is logged with the uncorrected share (``V >= 0``);
   With ``search > 0``, ``search`` more starts uniform in the band ``{0 <= V(x, T) <= search_band}`` (where
   a nearly right value's failures concentrate) are rolled out too; their failures are counterexamples like
   the calibration's, but they never enter ``delta`` or the share (those need uniform draws from ``V >= 0``);
2. **data where it failed**: the states of every failing trajectory from its start up to its first failing
   step (the first with ``l <= 0`` or a non-finite state; a reach or reach-avoid rollout that never touched
   ``l <= 0`` failed all the way, so all of it), each at its remaining time-to-go ``T - t``, with the payoff of
   the rest of the rollout from there (its *outcome*, ``<= 0`` on every such state), join a fixed-capacity
   *counterexample pool* (the newest
   first; older rounds' states fill what is left). Every training step replaces ``pool_share`` of the PDE
   collocation batch by pool states (all methods). For ``mpc`` / ``madr`` the MPC labels of the method's
   perspectives are regenerated from ``mpc.dataset_size`` pool states (the method's own supervision, put
   where the loop failed); ``vanilla`` gets only the collocation, so a comparison of methods stays fair.
   ``mpc_labels=False`` makes no MPC labels for ``mpc`` / ``madr`` either: the value is then refined as a
   vanilla value is (the PDE loss on the mixed batch, and the outcome hinge where ``labels="outcome"``);
3. **training**: ``steps_per_round`` Adam steps at the constant rate ``lr`` on the run's own losses, the step
   keys continuing the run's (``fold_in(PRNGKey(train.seed), k)``).

It stops when the estimated certified share reaches ``target_share``, when it has not grown by more than
``min_gain`` for ``patience`` rounds, when a calibration finds no counterexample, or after ``rounds`` rounds.
The refined run keeps the latest round whose share is within ``min_gain`` of the best (``select_round``; later
checkpoints are removed and ``refine.json`` says so). ``min_gain`` is a share of the box: where every round's
share lies within it of the best (a set a tenth of a percent of the box under the default 0.002), the rounds tie,
the latest is kept, and the result warns so (``tied_rounds``). Every round
ends with a checkpoint, so a killed refinement resumed with ``resume=True`` equals the uninterrupted one.

**The final certificate's samples are never used for training**: rounds draw from ``round_seed``; ``madr verify``
of a refined run refuses those seeds and the run's training seed, and by default certifies with
``certificate_seed`` (the smallest integer >= 0 not used by the refinement).
"""
from __future__ import annotations

import json
import os
import time
import warnings
from dataclasses import asdict, dataclass, field
from functools import partial
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import optax

from madr.evaluate import scenario as S
from madr.evaluate import verify as Vf
from madr.files import atomic_write_text, json_text
from madr.objectives import get_objective
from madr.simulate import simulate
from madr.systems import System
from madr.tables import markdown_table
from madr.training import run as R
from madr.training.checkpoint import list_checkpoints, newest_good_checkpoint, save_checkpoint
from madr.training.method import RunDirError, TrainingDiverged
from madr.training.trainer import DeepReach, TrainedValue, global_norm, make_loss, mpc_loss_key, sample_batch

ROUND_SEED_BASE = 1_000_000
LABELS = ("method", "outcome")
OBJECTIVES = ("avoid", "reach", "reach_avoid")  # the objectives whose runs refinement takes
STOP_RULES = ("rounds", "target_share", "patience", "min_gain")  # may change on --resume
POOL_KEY = 9_000_011


@dataclass(frozen=True)
class Refinement:
    """What a refinement does; ``check()`` names the first bad field. Times in seconds, shares in (0, 1]."""

    rounds: int = 6
    steps_per_round: int = 500
    target_share: float | None = None
    patience: int = 2
    min_gain: float = 0.002
    policy: str = "gradient"
    adversary: str = "value"
    epsilon: float = 1e-3
    beta: float = 1e-10
    n: int = 100_000
    attempts: int = 3
    calibration: int = 20_000
    search: int = 0
    search_band: float = 0.1
    dt: float = 0.05
    pool: int = 20_000
    pool_share: float = 0.5
    labels: str = "method"
    mpc_labels: bool = True
    outcome_weight: float = 1.0
    lr: float | None = None
    volume_samples: int = 200_000
    mpc_samples: int = 50
    mpc_iterations: int = 5
    mpc_horizon: int = 10
    mpc_dt: float | None = None
    chunk: int = 10_000

    def check(self) -> None:
        def count(name, lo=1):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < lo:
                raise ValueError(f"{name} must be an integer >= {lo}, got {v!r}")

        for name in ("rounds", "steps_per_round", "patience", "n", "attempts", "calibration", "pool",
                     "volume_samples", "mpc_samples", "mpc_iterations", "mpc_horizon", "chunk"):
            count(name)
        if self.target_share is not None and not 0.0 < self.target_share <= 1.0:
            raise ValueError(f"target_share must be in (0, 1], got {self.target_share}")
        count("search", 0)
        if not (np.isfinite(self.search_band) and self.search_band > 0):
            raise ValueError(f"search_band must be a finite number > 0, got {self.search_band}")
        if not 0.0 <= self.pool_share <= 1.0:
            raise ValueError(f"pool_share must be in [0, 1], got {self.pool_share}")
        for name in ("dt", "lr", "mpc_dt"):
            v = getattr(self, name)
            if v is not None and not (np.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {v}")
        if not (np.isfinite(self.min_gain) and self.min_gain >= 0):
            raise ValueError(f"min_gain must be a finite number >= 0, got {self.min_gain}")
        if self.labels not in LABELS:
            raise ValueError(f"labels must be one of {', '.join(LABELS)}, got {self.labels!r}")
        if not isinstance(self.mpc_labels, bool):
            raise ValueError(f"mpc_labels must be true or false, got {self.mpc_labels!r}")
        if not (np.isfinite(self.outcome_weight) and self.outcome_weight >= 0):
            raise ValueError(f"outcome_weight must be a finite number >= 0, got {self.outcome_weight}")
        if self.labels == "outcome" and self.pool_share == 0:
            raise ValueError("pool_share must be > 0 with labels 'outcome' (the outcome loss is on pool states)")
        if self.policy not in Vf.POLICIES:
            raise ValueError(f"policy must be one of {', '.join(Vf.POLICIES)}, got {self.policy!r}")
        S.check_levels(self.epsilon, self.beta)
        need = S.min_samples(self.epsilon, self.beta / self.attempts)
        if self.n < need:
            raise ValueError(f"n={self.n} is too small for any certificate at epsilon={self.epsilon:g}, "
                             f"beta={self.beta:g} ({self.attempts} attempts): need n >= {need}")


def round_seed(train_seed: int, r: int) -> int:
    """The seed of round ``r``'s calibration draw (and of its MPC labels)."""
    return ROUND_SEED_BASE + 1_000 * int(train_seed) + int(r)


def used_seeds(refine_meta: dict) -> list[int]:
    """The seeds a refined run's training drew from: its training seed and every calibration round's."""
    return sorted({int(refine_meta["train_seed"]), *(int(h["seed"]) for h in refine_meta["history"])})


def certificate_seed(refine_meta: dict) -> int:
    """The smallest integer >= 0 that the refinement did not draw from: the default seed of its certificate."""
    used, s = set(used_seeds(refine_meta)), 0
    while s in used:
        s += 1
    return s


def check_certificate_seed(meta: dict, seed: int | None) -> int:
    """The seed a certificate of a run with checkpoint ``meta`` uses: ``seed``, or by default 0 (an unrefined
    run) / ``certificate_seed`` (a refined run). A seed that a refined run's training drew from is refused
    (``ValueError``): its samples were used to choose where to train, so they cannot certify."""
    state = meta.get("refine")
    if not state:
        return 0 if seed is None else int(seed)
    if seed is None:
        return certificate_seed(state)
    if int(seed) in used_seeds(state):
        raise ValueError(f"seed {seed} drew this refined run's training data (training seed {state['train_seed']}, "
                         f"calibration rounds {ROUND_SEED_BASE + 1_000 * state['train_seed']}..); a certificate "
                         f"needs fresh samples: leave the seed out (default {certificate_seed(state)}) or choose "
                         f"another")
    return int(seed)


# ----- one calibration -------------------------------------------------------------------------
def calibrate(trained: TrainedValue, st: Refinement, seed: int, box: np.ndarray) -> dict:
    """Round statistics and the counterexamples of one calibration draw (see the module docstring).

    Returns a dict: ``stats`` (JSON-ready) and ``xs`` / ``taus`` (the failing trajectories' states up to
    their first failure, at their remaining time-to-go)."""
    system, T = trained.system, float(trained.system.horizon)
    mpc_dt = float(trained.config.mpc.dt if st.mpc_dt is None else st.mpc_dt)
    u, d, described = Vf.closed_loop(trained, st.adversary, T, st.dt, st.mpc_samples, st.mpc_iterations,
                                     st.mpc_horizon, mpc_dt, seed, st.policy)
    _, controller = Vf.value_control(trained, T, st.policy, mpc_samples=st.mpc_samples,
                                     mpc_iterations=st.mpc_iterations, mpc_horizon_steps=st.mpc_horizon,
                                     mpc_dt=mpc_dt, seed=seed)
    params, model = trained.params, trained.model
    value_T = jax.jit(lambda xs: model.batch_value(params, xs, jnp.full(xs.shape[0], T, xs.dtype)))
    key = jax.random.PRNGKey(seed)
    objective = get_objective(trained.config.objective)
    x_cal, v_cal = Vf.sample_level_set(system, value_T, 0.0, st.calibration, jax.random.fold_in(key, 1))
    xs, ls = _rollouts(system, u, d, x_cal, T, st)
    hs = _target_margins(system, objective, xs)
    bad, (ce_x, ce_tau, ce_o) = _counterexamples(xs, ls, T, st.dt, objective, hs)
    k_allowed = S.max_violations(st.n, st.epsilon, st.beta / st.attempts)
    delta = Vf.choose_level(v_cal, bad, 0.0, st.n, k_allowed)
    v_box = np.asarray(value_T(box))
    regions = {name: int(mask[bad].sum()) for name, (mask, _) in system.evaluation_subsets(x_cal).items()}
    stats = {
        "seed": int(seed), "controller": controller, "adversary": described,
        "delta": float(delta), "k": int(bad.sum()), "n_calibration": int(len(x_cal)),
        "failure_rate": float(bad.mean()), "nonfinite": int((np.isneginf(ls) | ~np.isfinite(hs)).any(axis=0).sum()),
        "above_delta_failures": int((bad & (v_cal >= delta)).sum()),
        "certified_share": float(np.mean(v_box >= delta)), "uncorrected_share": float(np.mean(v_box >= 0)),
        "failures_by_region": {**regions, "total": int(bad.sum())}, "counterexample_states": int(len(ce_x)),
    }
    if st.search:  # more rollouts near the boundary: counterexamples only, never delta (that needs uniform draws)
        x_s, _ = Vf.sample_level_set(system, value_T, 0.0, st.search, jax.random.fold_in(key, 2),
                                     upper=st.search_band)
        xs_s, ls_s = _rollouts(system, u, d, x_s, T, st)
        bad_s, extra = _counterexamples(xs_s, ls_s, T, st.dt, objective, _target_margins(system, objective, xs_s))
        ce_x, ce_tau, ce_o = (np.concatenate([a, b]) for a, b in zip((ce_x, ce_tau, ce_o), extra))
        stats.update(search=int(len(x_s)), search_band=float(st.search_band), search_failures=int(bad_s.sum()),
                     counterexample_states=int(len(ce_x)))
    return {"stats": stats, "pool": (ce_x.astype(np.float32), np.clip(ce_tau, 0.0, T).astype(np.float32),
                                     ce_o.astype(np.float32))}


def _rollouts(system, u, d, x0: np.ndarray, T: float, st: Refinement):
    """States (steps + 1, N, n) and margins l (steps + 1, N) of the closed loop from ``x0``, in chunks of
    ``st.chunk`` (``simulate`` compiles once per shape: the chunks share one)."""
    xs_all, ls_all = [], []
    for i in range(0, len(x0), st.chunk):
        part = x0[i:i + st.chunk]
        pad = st.chunk - len(part) if len(x0) > st.chunk else 0
        game = simulate(system, u, d, np.concatenate([part, np.repeat(part[-1:], pad, 0)]), T, st.dt)
        xs_all.append(game.xs[:, :len(part)])
        ls_all.append(game.ls[:, :len(part)])
    return np.concatenate(xs_all, axis=1), np.concatenate(ls_all, axis=1)


def _target_margins(system, objective, xs: np.ndarray) -> np.ndarray:
    """``h = -g`` of the states (steps + 1, N, n) as (steps + 1, N) for an objective with a target; for one
    without, ``zeros`` (its payoff ignores ``h``)."""
    if not objective.needs_target:
        return np.zeros(xs.shape[:2], np.float32)
    h = jax.jit(jax.vmap(lambda x: -system.target(x)))(jnp.asarray(xs.reshape(-1, xs.shape[-1])))
    return np.asarray(h).reshape(xs.shape[:2])


def _counterexamples(xs: np.ndarray, ls: np.ndarray, T: float, dt: float, objective=None, hs=None):
    """``(failed (N,), (states, times-to-go, outcomes))``: which rollouts failed (payoff ``<= 0`` under
    ``objective``, default avoid: ``l <= 0`` at some step), and the failing trajectories' states up to and with
    their first failing step (``l <= 0`` or non-finite; all steps where there is none), their remaining
    times-to-go, and the outcome from each (the objective's payoff of the rest of the rollout, ``madr.objectives``;
    avoid: the min of ``l`` from that step on; ``-inf`` as -1e3). ``ls`` is ``-inf`` where the state went
    non-finite (``madr.simulate``); ``hs`` the target margins ``h = -g`` (ignored without a target); a non-finite
    step makes every payoff up to it ``-inf`` (a failure, never a pass)."""
    objective = get_objective("avoid") if objective is None else objective
    hs = np.zeros_like(ls) if hs is None else hs
    ok = np.isfinite(ls) & np.isfinite(hs)
    suffix = np.asarray(objective.trajectory_payoff(jnp.asarray(np.where(ok, ls, 0.0)),
                                                    jnp.asarray(np.where(ok, hs, 0.0))))
    broken_later = np.flip(np.logical_or.accumulate(np.flip(~ok, 0), axis=0), 0)  # a non-finite step at or after k
    suffix = np.where(broken_later, -np.inf, suffix)
    bad = suffix[0] <= 0
    stop = ~ok | ((ls <= 0) if objective.uses_failure else False)
    first = np.where(stop.any(axis=0), np.argmax(stop, axis=0), xs.shape[0] - 1)
    steps = np.arange(xs.shape[0])
    keep = (steps[:, None] <= first[None, :]) & bad[None, :]
    ce_x = np.swapaxes(xs, 0, 1)[keep.T]
    ce_tau = np.broadcast_to(T - steps[None, :] * dt, keep.T.shape)[keep.T]
    ce_o = np.maximum(suffix.T[keep.T], -1e3)
    return bad, (ce_x, ce_tau, ce_o)


# ----- the refinement's training step ------------------------------------------------------------
def make_refine_step(method: DeepReach, lr: float, pool_rows: int, outcome_weight: float = 0.0):
    """Compiled ``step(params, opt_state, k, pool_xs, pool_taus, pool_outcomes, pool_count, data)``: the run's PDE
    loss with the first ``pool_rows`` collocation points replaced by pool states, plus (MPC methods, ``data``
    given) ``mpc.weight`` times the MPC loss, as in training, plus ``outcome_weight`` times the mean of
    ``max(V - outcome, 0)`` over those pool states (``labels="outcome"``); Adam at the constant rate ``lr``."""
    cfg, model, sup = method.cfg, method.model, method.supervisor
    loss_fn = make_loss(model, cfg.objective, cfg.train.pde_loss)
    optimizer = optax.adam(optax.constant_schedule(lr))
    m = cfg.mpc

    def step(params, opt_state, k, pool_xs, pool_taus, pool_outcomes, pool_count, data):
        xs, taus, _ = sample_batch(model.system, cfg.train, k, None, partial(model.batch_value, params))
        if pool_rows:
            key = jax.random.fold_in(jax.random.fold_in(jax.random.PRNGKey(cfg.train.seed), POOL_KEY), k)
            u = jax.random.uniform(key, (pool_rows,))
            idx = jnp.minimum((u * pool_count).astype(jnp.int32), pool_count - 1)
            xs = xs.at[:pool_rows].set(pool_xs[idx])
            taus = taus.at[:pool_rows].set(pool_taus[idx])
        l_pde, grads = jax.value_and_grad(loss_fn)(params, xs, taus)
        out = {"pde_loss": l_pde, "loss": l_pde}
        if pool_rows and outcome_weight:
            def hinge(p):
                v = model.batch_value(p, pool_xs[idx], pool_taus[idx])
                return jnp.mean(jnp.maximum(v - pool_outcomes[idx], 0.0))

            l_out, g_out = jax.value_and_grad(hinge)(params)
            grads = jax.tree_util.tree_map(lambda a, b: a + outcome_weight * b, grads, g_out)
            out.update(loss=out["loss"] + outcome_weight * l_out, outcome_loss=l_out)
        if data is not None:
            l_mpc, g_mpc = jax.value_and_grad(sup.loss)(params, data, mpc_loss_key(cfg.train.seed, k))
            lam = (m.weight * global_norm(grads) / (global_norm(g_mpc) + 1e-12) if m.balance == "gradnorm"
                   else m.weight)
            grads = jax.tree_util.tree_map(lambda a, b: a + lam * b, grads, g_mpc)
            out.update(loss=out["loss"] + lam * l_mpc, mpc_loss=l_mpc)
        updates, opt_state = optimizer.update(grads, opt_state, params)
        return optax.apply_updates(params, updates), opt_state, out

    return jax.jit(step)


POOL = ("xs", "taus", "outcomes")


def merge_pool(new: tuple, old: tuple, capacity: int, seed: int) -> tuple:
    """Pools are ``(states, times-to-go, outcomes)``: the newest counterexamples first (a uniform subset of them
    if they exceed ``capacity``), then a uniform subset of the older pool in what is left."""
    rng = np.random.default_rng(seed)
    if len(new[0]) > capacity:
        pick = np.sort(rng.choice(len(new[0]), capacity, replace=False))
        new = tuple(a[pick] for a in new)
    room = capacity - len(new[0])
    if room and len(old[0]):
        pick = np.sort(rng.choice(len(old[0]), min(room, len(old[0])), replace=False))
        new = tuple(np.concatenate([a, b[pick]]) for a, b in zip(new, old))
    return new


def _padded(pool: tuple, capacity: int):
    out = []
    for a in pool:
        z = np.zeros((capacity, *a.shape[1:]), np.float32)
        z[:len(a)] = a
        out.append(jnp.asarray(z))
    return (*out, jnp.asarray(max(len(pool[0]), 1), jnp.int32))


# ----- the command --------------------------------------------------------------------------------
@dataclass(frozen=True)
class RefineResult:
    """What ``refine`` wrote: the refined run ``out``, its ``record`` (refine.json) and ``figure`` (refine.png,
    None where it could not be written); ``finished_before``: nothing changed, the refinement had finished."""

    out: Path
    history: list[dict]
    selected_round: int
    stop_reason: str
    wall_s: float
    finished_before: bool = False
    record: dict = field(default_factory=dict, repr=False)
    figure: Path | None = None

    def to_json(self) -> str:
        return json_text(self.record)

    def to_markdown(self) -> str:
        """The rounds, why it stopped, what it kept, and the closed loop (its shares are estimates, not a
        certificate)."""
        state, out = self.record, self.out
        rows = [(h["round"], h["step"], f"{h['delta']:.4g}", f"{h['k']} / {h['n_calibration']:,}",
                 f"{100 * h['certified_share']:.2f}%", f"{100 * h['uncorrected_share']:.2f}%",
                 ", ".join(f"{k} {v}" for k, v in h["failures_by_region"].items()) or "-", f"{h.get('wall_s', 0):.0f}")
                for h in state["history"]]
        seeds, last = [h["seed"] for h in state["history"]], state["history"][-1]
        return "\n".join(
            ([f"{out}: the refinement had already finished; nothing changed"] if self.finished_before else [])
            + [markdown_table(("round", "step", "delta", "k / N", "certified share", "uncorrected share",
                               "failures by region", "wall s"), rows, "rrrrrrlr"),
               f"stopped: {state['stop_reason']}; kept round {state['selected_round']} (step {state['selected_step']}) "
               f"in {out}" + (f"; figure {self.figure}" if self.figure else ""),
               f"closed loop: {last['controller']} vs {last['adversary']}; the shares are estimates from the rounds' "
               f"own calibration draws (seeds {seeds[0]}..{seeds[-1]}), not a certificate"])


def _result(out: Path, state: dict, finished_before: bool, warn) -> RefineResult:
    """The finished refinement's result, after drawing ``out/refine.png``."""
    from madr.evaluate.figures import try_figure
    from madr.plots import plot_refinement

    record = _public(state)
    last = record["history"][-1]
    tie = tied_rounds(record["history"], float(record["settings"]["min_gain"]))
    if tie:
        (warn or warnings.warn)(tie)
    png = try_figure(plot_refinement, record, out / "refine.png", f"{last['controller']} vs {last['adversary']}"[:110],
                     warn=warn)
    return RefineResult(out, record["history"], record["selected_round"], record["stop_reason"],
                        float(record["wall_s"]), finished_before, record, png)


def default_lr(cfg) -> float:
    """The training's final learning rate (its schedule's end): refinement continues where training stopped."""
    t = cfg.train
    return float(t.lr if t.lr_decay == "none" else t.lr * t.lr_final_fraction)


def _training_state(saved: dict) -> dict:
    """A checkpoint's contents as ``DeepReach.restore`` takes them: the run loop's and refinement's own arrays
    left out (refinement regenerates its MPC labels every round)."""
    extra = {k: a for k, a in saved["extra"].items() if not k.startswith((R.WINDOW, "refine."))}
    return {**saved, "extra": extra}


def refine(run: str | Path, out: str | Path, st: Refinement, resume: bool = False, progress: bool = True,
           system: System | str | None = None, log=print, grid=None, truth_samples: int = 200_000,
           warn=None) -> RefineResult:
    """Refine the run at ``run`` into the new run directory ``out`` (see the module docstring); ``resume``
    continues ``out``. Nothing is written before the inputs are checked; ``run`` is never changed. The figure
    ``out/refine.png`` is drawn last (``warn``, default ``warnings.warn``: told when it cannot be written).

    ``grid``: a ``GridSolution`` of the same game; each round then also logs its delta's set against it over
    ``truth_samples`` uniform box samples (``madr.evaluate.truth.whole_box``; logging only, never training
    data)."""
    st.check()
    run, out = Path(run), Path(out)
    base = R.load_value(run, system)
    if not isinstance(base, TrainedValue):
        raise RunDirError(f"refinement needs a learned value (vanilla, mpc or madr); {run} is a "
                          f"{base.config.method} run")
    cfg, sys_ = base.config, base.system
    if cfg.objective not in OBJECTIVES:  # a claim that a closed loop can fail: follow's V > 0 is not one
        raise ValueError(f"refinement needs a value whose V > 0 claims a win a closed loop can lose (objective "
                         f"{', '.join(OBJECTIVES)}); {run} is a {cfg.objective} run")
    if st.adversary not in Vf.ADVERSARIES:  # another run's player II: it must play this game
        if not Path(st.adversary).exists():
            raise ValueError(f"adversary must be value, mpc or a run directory; got {st.adversary!r}")
        from madr.evaluate.players import run_pursuer

        run_pursuer(base, st.adversary)
    if grid is not None:
        from madr.evaluate.brt import check_grid_matches

        try:
            check_grid_matches(sys_, grid, cfg.objective)
            grid.tau_index(float(sys_.horizon))
        except ValueError as exc:
            raise ValueError(f"grid: {exc}") from None
    if run.is_dir():
        base_ckpt, base_saved = newest_good_checkpoint(run)
    else:
        from madr.training.checkpoint import read_checkpoint

        base_ckpt, base_saved = run, read_checkpoint(run)
    if out.resolve() == (run if run.is_dir() else run.parent).resolve():
        raise RunDirError(f"out {out} is the run being refined; refinement writes a new run directory")
    lr = default_lr(cfg) if st.lr is None else st.lr
    settings = {**asdict(st), "lr": lr}
    saved = _check_out(out, resume, settings, cfg)
    state = None
    if saved is not None:
        state = saved["meta"]["refine"]
        if (out / "refine.json").is_file():
            done = json.loads((out / "refine.json").read_text())
            state = done if done.get("finished") else state
        state = {**state, "settings": _with_defaults(state["settings"])}
        if state.get("finished"):
            if not _extends(state, st):
                _finalize(out, state, cfg, sys_)  # idempotent: completes a finish that a kill interrupted
                return _result(out, state, True, warn)
            state = _reopen(state, settings)  # more rounds asked of a refinement that ran out of rounds
            (out / "refine.json").unlink(missing_ok=True)
        state["settings"] = settings
    method = DeepReach(cfg, sys_)
    method.restore(_training_state(saved if saved is not None else base_saved))
    if state is None:
        state = {"source": str(run), "source_checkpoint": str(base_ckpt), "source_step": int(base_saved["step"]),
                 "train_seed": int(cfg.train.seed), "settings": settings, "history": [], "finished": False,
                 "source_wall_s": float(base_saved["meta"].get("wall_s", 0.0)), "wall_s": 0.0}
    base_meta = {k: v for k, v in base_saved["meta"].items() if k != "refine"}
    empty = (np.zeros((0, sys_.state_dim), np.float32), np.zeros(0, np.float32), np.zeros(0, np.float32))
    pool = _stored_pool(saved) if saved is not None else empty
    r0 = len(state["history"])
    step0 = state["source_step"] + r0 * st.steps_per_round
    box = np.asarray(sys_.sample_states(jax.random.PRNGKey(ROUND_SEED_BASE - 1), st.volume_samples))
    step_fn = make_refine_step(method, lr, int(round(st.pool_share * cfg.train.batch_size)),
                               st.outcome_weight if st.labels == "outcome" else 0.0)
    out.mkdir(parents=True, exist_ok=True)
    lock = R.RunLock(out).acquire()
    metrics_path = R.open_run_dir(cfg, out, saved is not None, step0)
    t0, prior = time.perf_counter(), float(state["wall_s"])
    wall = lambda: prior + time.perf_counter() - t0
    bar = R.progress_bar(progress, st.rounds * st.steps_per_round, r0 * st.steps_per_round, "step", "refine")
    stop_reason = None
    try:
        if saved is None:  # the source's value is round 0's starting point, kept for a rollback
            _save(out, method, cfg, base_meta, state, step0, pool)
        with open(metrics_path, "a") as metrics:
            for r in range(r0, st.rounds + 1):
                # the value as read (method.model is the one fitted: raw for model.project: read)
                tr = TrainedValue(cfg, sys_, base.model, method.params, step0, base_meta)
                bar.set_description(f"refine round {r}: calibration")
                tc = time.perf_counter()
                cal = calibrate(tr, st, round_seed(cfg.train.seed, r), box)
                rec = {"round": r, "step": step0, **cal["stats"], "calibration_s": round(time.perf_counter() - tc, 2)}
                if grid is not None:
                    from madr.evaluate.truth import whole_box

                    t = whole_box(tr, grid, float(sys_.horizon), rec["delta"], n=truth_samples, seed=ROUND_SEED_BASE - 2)
                    rec["truth"] = {k: t[k] for k in ("exact", "true_safe_share", "recovery", "boundary_recovery",
                                                      "certified_false_safe", "uncorrected_boundary_recovery",
                                                      "uncorrected_false_safe")}
                state["history"].append(rec)
                stop_reason = _stop(state["history"], st) or (f"{st.rounds} rounds done" if r == st.rounds else None)
                if stop_reason:
                    rec["wall_s"] = round(wall(), 2)
                    metrics.write(json.dumps({"step": step0, "event": "refine_round", **rec}) + "\n")
                    break
                pool = merge_pool(cal["pool"], pool, st.pool, round_seed(cfg.train.seed, r))
                data = None
                if method.supervisor.active and st.mpc_labels:
                    bar.set_description(f"refine round {r}: MPC labels")
                    tl = time.perf_counter()
                    data, labels = _labels(method, pool[0], pool[1], round_seed(cfg.train.seed, r))
                    rec.update(labels=labels, labels_s=round(time.perf_counter() - tl, 2))
                padded = _padded(pool, st.pool)
                bar.set_description(f"refine round {r}: training")
                losses = []
                for k in range(step0, step0 + st.steps_per_round):
                    method.params, method.opt_state, m = step_fn(method.params, method.opt_state,
                                                                 jnp.asarray(k, jnp.int32), *padded, data)
                    losses.append(float(m["loss"]))
                    if not np.isfinite(losses[-1]):
                        raise TrainingDiverged(f"refinement diverged at step {k + 1} (loss {losses[-1]}); lower "
                                               f"`lr` (now {lr:g}); the last round's checkpoint is kept")
                    bar.update(1)
                    if (k + 1) % 50 == 0:
                        bar.set_postfix(loss=f"{np.mean(losses[-50:]):.3e}", share=f"{rec['certified_share']:.3f}",
                                        refresh=False)
                rec.update(pool=int(len(pool[0])), loss=float(np.mean(losses)), wall_s=round(wall(), 2))
                metrics.write(json.dumps({"step": step0, "event": "refine_round", **rec}) + "\n")
                metrics.flush()
                if log:
                    bar.write(_round_line(rec)) if progress else log(_round_line(rec))
                step0 += st.steps_per_round
                state["wall_s"] = wall()
                _save(out, method, cfg, base_meta, state, step0, pool)
        if log:
            log(_round_line(state["history"][-1]))
        selected = select_round(state["history"], st.min_gain)
        state.update(finished=True, stop_reason=stop_reason, selected_round=selected, wall_s=wall(),
                     selected_step=state["source_step"] + selected * st.steps_per_round)
        state["certificate_seed"] = certificate_seed(state)
        atomic_write_text(out / "refine.json", json_text(state))  # the finish marker, written first
        _finalize(out, state, cfg, sys_)
    finally:
        bar.close()
        lock.release()
    return _result(out, state, False, warn)


def _extends(state: dict, st: Refinement) -> bool:
    """Whether a finished refinement goes on under ``st``: it stopped only for running out of rounds (its last
    round is its value, nothing rolled back) and ``st`` asks for more."""
    last = len(state["history"]) - 1
    return state["stop_reason"].endswith("rounds done") and state["selected_round"] == last and st.rounds > last


def _reopen(state: dict, settings: dict) -> dict:
    """The state of a finished refinement as it was before its last calibration (which is redone, with the same
    seed and parameters, as the first of the new rounds)."""
    state = {k: v for k, v in state.items() if k not in ("stop_reason", "selected_round", "selected_step",
                                                          "certificate_seed")}
    return {**state, "history": state["history"][:-1], "finished": False, "settings": settings}


def _finalize(out: Path, state: dict, cfg, system) -> None:
    """Make the selected round's checkpoint the run's newest, carrying the finished record; remove the
    rolled-back rounds' checkpoints (their statistics stay in ``refine.json``). Safe to repeat."""
    keep = int(state["selected_step"])
    ckpt, saved = _checkpoint_at(out, keep)
    if not saved["meta"]["refine"].get("finished"):
        sel = DeepReach(cfg, system)
        sel.restore(_training_state(saved))
        base_meta = {k: v for k, v in saved["meta"].items() if k not in ("refine", "wall_s")}
        _save(out, sel, cfg, base_meta, state, keep, _stored_pool(saved))
    for s, p in list_checkpoints(out):
        if s > keep:
            p.unlink(missing_ok=True)
    atomic_write_text(out / "summary.json", json_text({
        "refined_from": state["source"], "rounds": len(state["history"]) - 1, "selected_round": state["selected_round"],
        "stop_reason": state["stop_reason"], "steps": keep,
        "wall_s": round(state["source_wall_s"] + state["wall_s"], 2), "refine_wall_s": round(state["wall_s"], 2),
        "certificate_seed": state["certificate_seed"], "method": cfg.method, "system": system.name}))


def select_round(history: list[dict], min_gain: float) -> int:
    """The round whose value the refined run keeps: the latest whose estimated certified share is within
    ``min_gain`` of the best (shares closer than that are ties, and a tie goes to the more refined value)."""
    best = max(h["certified_share"] for h in history)
    return max(i for i, h in enumerate(history) if h["certified_share"] >= best - min_gain)


def tied_rounds(history: list[dict], min_gain: float) -> str | None:
    """A warning when ``min_gain`` cannot tell the rounds apart: their estimated certified shares differ, but all
    by at most ``min_gain`` (a share of the box), so every round ties with the best and ``select_round`` keeps the
    latest whatever the shares are. None where some round is more than ``min_gain`` below the best, or where all
    shares are equal."""
    shares = [float(h["certified_share"]) for h in history]
    spread = max(shares) - min(shares)
    if len(shares) < 2 or not 0.0 < spread <= min_gain:
        return None
    return (f"the {len(shares)} rounds' estimated certified shares ({min(shares):.3g} to {max(shares):.3g} of the "
            f"box) all lie within min_gain {min_gain:g} of the best, so they tie and the latest round is kept; a "
            f"min_gain below their differences (--min-gain) lets the stopping rule and the selection tell them apart")


def _stop(history: list[dict], st: Refinement) -> str | None:
    last = history[-1]
    if st.target_share is not None and last["certified_share"] >= st.target_share:
        return f"target share {st.target_share:g} reached ({last['certified_share']:.4f})"
    if last["k"] == 0 and not last.get("search_failures"):
        return "no counterexample among the calibration rollouts" + (" and the search's" if st.search else "")
    if len(history) > st.patience:
        before = max(h["certified_share"] for h in history[:-st.patience])
        if max(h["certified_share"] for h in history[-st.patience:]) <= before + st.min_gain:
            return f"no growth: the estimated certified share has not grown by > {st.min_gain:g} in {st.patience} rounds"
    return None


def _labels(method: DeepReach, pool_x, pool_t, seed: int):
    """MPC labels of the method's perspectives from ``mpc.dataset_size`` pool states (uniform, with
    replacement where the pool is smaller), times-to-go on the MPC's dt lattice."""
    from madr.mpc import generate_dataset

    sup, m, T = method.supervisor, method.cfg.mpc, method.system.horizon
    key = jax.random.PRNGKey(seed)
    idx = np.asarray(jax.random.randint(jax.random.fold_in(key, 3), (m.dataset_size,), 0, len(pool_x)))
    x0 = pool_x[idx]
    tau0 = np.clip(np.round(pool_t[idx] / m.dt) * m.dt, 0.0, T).astype(np.float32)
    data, counts = {}, {}
    for i, (p, mpc) in enumerate(sup.mpcs.items()):
        d = generate_dataset(mpc, method.params, jax.random.fold_in(key, 10 + i), m.dataset_size, T, T, m.chunk,
                             starts=(x0, tau0))
        data[p] = sup._pad(d)
        counts[p] = int(d["values"].size)
    sup.data = data
    return data, counts


def _with_defaults(settings: dict) -> dict:
    """A stored refinement's settings with the fields added since it ran at their defaults (what it did)."""
    return {**{k: v for k, v in asdict(Refinement()).items() if k not in settings}, **settings}


def _check_out(out: Path, resume: bool, settings: dict, cfg):
    if out.exists() and not out.is_dir():
        raise RunDirError(f"out {out} is a file, not a directory")
    if resume:
        latest, saved = newest_good_checkpoint(out)
        if latest is None or "refine" not in saved["meta"]:
            raise RunDirError(f"nothing to resume: {out} holds no refinement checkpoint")
        strip = lambda d: {k: v for k, v in d.items() if k not in STOP_RULES}
        had = _with_defaults(saved["meta"]["refine"]["settings"])
        if strip(had) != strip(settings):
            diff = R.config_diff(strip(had), strip(settings))
            raise RunDirError(f"resume continues the refinement's own settings (only its stopping rules "
                              f"{', '.join(STOP_RULES)} may change); these differ: {diff}")
        if saved["config"] != cfg.to_dict():
            raise RunDirError(f"{out} refines another run's config: {R.config_diff(saved['config'], cfg.to_dict())}")
        return saved
    if out.exists() and any(out.iterdir()):
        raise RunDirError(f"out {out} is not empty; pass `resume` to continue a refinement there or choose a "
                          f"new `out`")
    parent = next((p for p in [out, *out.parents] if p.exists()), Path("."))
    if not os.access(parent, os.W_OK | os.X_OK):
        raise RunDirError(f"out {out}: {parent} is not writable")
    return None


def _checkpoint_at(out: Path, step: int):
    from madr.training.checkpoint import checkpoint_path, read_checkpoint

    path = checkpoint_path(out, step)
    return path, read_checkpoint(path)


def _stored_pool(saved: dict) -> tuple:
    return tuple(np.asarray(saved["extra"][f"refine.pool_{k}"], np.float32) for k in POOL)


def _save(out, method, cfg, base_meta, state, step, pool):
    meta = {**base_meta, "refine": _public(state), "wall_s": float(state["source_wall_s"] + state["wall_s"])}
    extra = {f"refine.pool_{k}": np.asarray(a, np.float32) for k, a in zip(POOL, pool)}
    save_checkpoint(out, step, method.params, method.opt_state, cfg.to_dict(), meta, keep=None, extra=extra)


def _public(state: dict) -> dict:
    return json.loads(json_text(state))


def _round_line(rec: dict) -> str:
    regions = ", ".join(f"{k} {v}" for k, v in rec["failures_by_region"].items() if k != "total")
    t = rec.get("truth") or {}
    truth = (f", vs grid: boundary recovery {100 * t['boundary_recovery']:.2f}%, false-safe "
             f"{t['certified_false_safe']:.2e}" if t.get("boundary_recovery") is not None else "")
    return (f"round {rec['round']}: delta {rec['delta']:.4g}, k/N {rec['k']}/{rec['n_calibration']}, "
            f"certified share {100 * rec['certified_share']:.2f}% (uncorrected {100 * rec['uncorrected_share']:.2f}%)"
            + (f", failures in: {regions}" if regions else "") + truth + f", wall {rec.get('wall_s', 0):.0f} s")
