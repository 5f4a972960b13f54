"""Sampling-based MPC value labels (the paper's Algorithm 1), both perspectives.

For start states ``x0`` with times-to-go ``tau0`` (multiples of ``dt``), the
optimising player samples ``N`` input sequences of ``H`` steps around a
nominal sequence (first the input set's centre, standard deviation the set's
half-width or radius, shrinking by ``std_decay`` per iteration) while the
opponent plays the current network's value-gradient policy at every step:

* control perspective: u sampled, ``d = argmin_d grad V . w(x) d``; label = highest J;
* disturbance perspective: d sampled, ``u = argmax_u grad V . g(x) u``; label = lowest J.

``J`` = the objective's payoff of the rollout (``madr.objectives``: ``min_h
l(x_h)`` for avoid, ``max`` for follow, ``max_h min(h(x_h), min_{r <= h}
l(x_r))`` for reach-avoid), with ``V_theta(x_H, tau0 - H dt)`` as the payoff
after the last step when the rollout ends before the remaining horizon (cost
to go). ``K`` refinement
iterations are elitist: the best sequence so far is sample 0 of every
iteration, so the best J never gets worse and is always a value some rollout
achieved. ``warm_start='policy'`` makes the first nominal and incumbent the
optimising player's own value-gradient policy (played at each state's
remaining time-to-go, against the same opponent), so the label is never worse
for that player than the network's own closed loop; with a horizon that
covers the whole game (no cost to go) such a label is a payoff achieved
without the network's value, only its policies. ``mode='mppi'`` moves the
nominal to the softmax-weighted mean (temperature ``temperature``) instead of
the best sample.

With ``trajectory_labels`` every state of the best rollout is labelled with
its remaining time and the J of its own suffix (again a value achieved by the
rollout), which gives ``H + 1`` labels per start state for one extra rollout.

Network evaluations per start state: ``K N H`` value gradients (opponent) +
``K N`` values (cost to go) + ``H`` gradients for the final labelled rollout
(+ ``H`` own and ``H`` opponent gradients for a ``policy`` warm start), where
``H`` counts only the steps left in the game: a rollout stops at the end of
the game, a batch's at its longest start's (``held_scan``), and
``generate_dataset`` labels its starts sorted by time-to-go. Each start's
sampling noise is keyed by its index, so a dataset does not depend on how it
is chunked or split across devices.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from madr.sets import Ball, Box
from madr.integrate import INTEGRATORS, integrate  # noqa: F401 (integrate: re-exported)
from madr.objectives import OBJECTIVES, get_objective
from madr.systems.base import System

PERSPECTIVES = ("control", "disturbance")
MODES = ("sbmpc", "mppi")
WARM_STARTS = ("centre", "policy")


class Labels(NamedTuple):
    """Padded label arrays: states (L, n), times-to-go (L,), values (L,), valid (L,) bool."""

    xs: jax.Array
    taus: jax.Array
    values: jax.Array
    valid: jax.Array


def held_scan(body, carry, length: int, steps, held=None):
    """``jax.lax.scan(body, carry, jnp.arange(length))`` computed for its first ``steps`` steps only
    (traced; more than ``length`` counts as ``length``): the outputs of the steps not computed repeat the last computed output
    (``held``, default zeros, if ``steps`` is 0), and the carry is the last computed. Equal to the scan
    wherever the body, from step ``steps`` on, would hold its carry and repeat its output. Under ``vmap``
    give every row the same ``steps`` (a value from outside the ``vmap``): rows' own ``steps`` make the
    loop run their largest and select every carry at every step, which costs more than it saves."""
    steps = jnp.minimum(steps, length)
    y0 = jax.eval_shape(lambda c: body(c, jnp.int32(0))[1], carry)
    ys0 = jax.tree.map(lambda a: jnp.zeros((length,) + a.shape, a.dtype), y0)
    if held is None:
        held = jax.tree.map(lambda a: jnp.zeros(a.shape, a.dtype), y0)

    def step(state):
        h, c, ys, _ = state
        c, y = body(c, h)
        return h + 1, c, jax.tree.map(lambda a, b: a.at[h].set(b), ys, y), y

    _, carry, ys, last = jax.lax.while_loop(lambda s: s[0] < steps, step, (jnp.int32(0), carry, ys0, held))
    done = jnp.arange(length) < steps
    ys = jax.tree.map(lambda a, b: jnp.where(done.reshape((-1,) + (1,) * b.ndim), a, b), ys, last)
    return carry, ys


def _spread(s) -> np.ndarray:
    if isinstance(s, Box):
        return s.half_width
    if isinstance(s, Ball):
        return np.full(s.dim, s.radius)
    raise TypeError(f"unsupported input set {s!r}")


@dataclass(frozen=True)
class MPC:
    """Algorithm 1 for one system, value function, perspective and objective.

    ``value(params, x, tau)`` is the current value (a ``ValueModel.value``, or
    any function of that signature, e.g. a closed-form value in tests).
    ``opponent(x, tau) -> input`` (one state), if given, plays the non-optimising
    player instead of the value's gradient policy (e.g. a frozen actor whose
    exploitability is measured).
    """

    system: System
    value: Callable
    perspective: str = "control"
    objective: str = "avoid"
    samples: int = 100
    iterations: int = 10
    horizon_steps: int = 10
    dt: float = 0.02
    integrator: str = "rk4"
    mode: str = "sbmpc"
    temperature: float = 0.1
    std_decay: float = 0.7
    opponent_time: str = "curriculum"
    trajectory_labels: bool = True
    opponent: Callable | None = None
    warm_start: str = "centre"

    def __post_init__(self):
        checks = [
            (self.perspective in PERSPECTIVES, f"perspective must be one of {', '.join(PERSPECTIVES)}"),
            (self.objective in OBJECTIVES, f"objective must be one of {', '.join(OBJECTIVES)}"),
            (self.mode in MODES, f"mode must be one of {', '.join(MODES)}"),
            (self.integrator in INTEGRATORS, f"integrator must be one of {', '.join(INTEGRATORS)}"),
            (self.opponent_time in ("curriculum", "remaining"), "opponent_time must be curriculum or remaining"),
            (self.warm_start in WARM_STARTS, f"warm_start must be one of {', '.join(WARM_STARTS)}"),
            (self.samples >= 2 and self.iterations >= 1 and self.horizon_steps >= 1, "need samples >= 2, iterations >= 1, horizon_steps >= 1"),
            (self.dt > 0 and self.temperature > 0 and 0 < self.std_decay <= 1, "need dt > 0, temperature > 0, 0 < std_decay <= 1"),
        ]
        for ok, msg in checks:
            if not ok:
                raise ValueError(f"MPC: {msg}")

    # ----- pieces ----------------------------------------------------------
    @property
    def _own_set(self):
        return self.system.control_set if self.perspective == "control" else self.system.disturbance_set

    @property
    def _objective(self):
        return get_objective(self.objective)

    def _better(self, a, b):
        """a is a better J than b for the optimising player."""
        return a > b if self.perspective == "control" else a < b

    def _inputs(self, params, x, a, tau_opp):
        if self.opponent is not None:
            o = self.opponent(x, tau_opp)
            return (a, o) if self.perspective == "control" else (o, a)
        p = jax.grad(self.value, argnums=1)(params, x, tau_opp)
        if self.perspective == "control":
            return a, self.system.optimal_disturbance(x, p)
        return self.system.optimal_control(x, p), a

    def _step(self, params, x, a, h, tau0, tau_opp, n_steps):
        """State after step ``h`` of a rollout from time-to-go ``tau0``, the searcher playing ``a``; a state
        past the game's end (``h >= n_steps``) stays where it is."""
        t_opp = tau_opp if self.opponent_time == "curriculum" else tau0 - h * self.dt
        u, d = self._inputs(params, x, a, t_opp)
        return jnp.where(h < n_steps, integrate(self.system, x, u, d, self.dt, self.integrator), x)

    def steps_left(self, tau0):
        """Rollout steps a start with time-to-go ``tau0`` has in the game: ``round(tau0 / dt)``."""
        return jnp.round(tau0 / self.dt).astype(jnp.int32)

    def batch_steps(self, tau0s, extra: int = 0):
        """The steps a batch's rollouts compute together (one number for the whole ``vmap``, ``held_scan``):
        its longest game's ``steps_left``, plus ``extra``, capped at H."""
        return jnp.minimum(jnp.max(self.steps_left(tau0s)) + extra, self.horizon_steps)

    def rollout(self, params, x0, tau0, seq, tau_opp, record: bool = False, steps=None):
        """J of one input sequence ``seq`` (H, m) from ``x0``; with ``record`` also the suffix labels.
        ``steps``: how many of the H steps to compute, at least this start's ``steps_left`` (default:
        exactly that, capped at H); under ``vmap`` pass ``batch_steps``."""
        H, dt = self.horizon_steps, self.dt
        obj = self._objective
        n_steps = self.steps_left(tau0)  # steps left to the horizon
        steps = jnp.minimum(n_steps, H) if steps is None else steps

        def body(x, h):
            x_next = self._step(params, x, seq[h], h, tau0, tau_opp, n_steps)
            return x_next, x_next

        # Steps from n_steps on leave the state where it is: they are not computed (held_scan).
        x_end, xs = held_scan(body, x0, H, steps, x0)
        xs_all = jnp.concatenate([x0[None], xs])
        ls_all, hs_all = jax.vmap(lambda x: obj.margins(self.system, x))(xs_all)
        at = jnp.arange(H + 1)
        valid = at <= jnp.minimum(n_steps, H)  # state h is in the game while h dt <= tau0
        cut = n_steps > H  # rollout ends before the remaining horizon: add the cost to go
        v_end = self.value(params, x_end, jnp.maximum(tau0 - H * dt, 0.0))
        later = jnp.where(cut, v_end, jnp.asarray(obj.neutral, v_end.dtype))
        # Labels along the rollout: state h has time-to-go tau0 - h dt and the payoff of its own suffix.
        suffix = obj.trajectory_payoff(ls_all, hs_all, later, valid)
        if not record:
            return suffix[0]
        return suffix[0], Labels(xs_all, tau0 - at * dt, suffix, valid)

    def policy_sequence(self, params, x0, tau0, tau_opp, steps=None):
        """The optimising player's own value-gradient inputs (H, m) along the rollout ``rollout`` makes of
        them from ``x0``: at step h the gradient of V at the remaining time-to-go ``tau0 - h dt``.
        ``steps``: as ``rollout``'s, at least ``steps_left + 2`` (default: that, capped at H)."""
        H, dt = self.horizon_steps, self.dt
        n_steps = self.steps_left(tau0)

        def body(x, h):
            p = jax.grad(self.value, argnums=1)(params, x, jnp.maximum(tau0 - h * dt, 0.0))
            own = (self.system.optimal_control(x, p) if self.perspective == "control"
                   else self.system.optimal_disturbance(x, p))
            own = self._own_set.clip(own)
            return self._step(params, x, own, h, tau0, tau_opp, n_steps), own

        # From step n_steps + 1 on the state is held and the time-to-go is 0 (tau0 is within dt / 2 of
        # n_steps dt), so every later input is step n_steps + 1's: held_scan stops there.
        _, seq = held_scan(body, x0, H, jnp.minimum(n_steps + 2, H) if steps is None else steps)
        return seq

    # ----- Algorithm 1 -----------------------------------------------------
    def solve(self, params, key, x0s, tau0s, tau_opp, init=None, index=None):
        """Best sequences and their J for a batch of start states: (M, H, m), (M,).

        Start ``i``'s sampling noise comes from ``fold_in(key, index[i])`` (default ``index``:
        ``0 .. M-1``), so its sequence and J depend on the key, its index and its own state only,
        not on the starts it shares the batch with: labels are the same however a dataset is
        chunked, ordered, padded or split across devices (up to float rounding). ``init`` (M, H, m):
        the first nominal and incumbent sequences (default: the input set's centre), e.g. a
        warm start the search must then beat.
        """
        M = x0s.shape[0]
        index = jnp.arange(M) if index is None else jnp.asarray(index)
        row_keys = jax.vmap(lambda i: jax.random.fold_in(key, i))(index)
        own = self._own_set
        m = own.dim
        H, N = self.horizon_steps, self.samples
        centre = jnp.asarray(own.center, x0s.dtype)
        spread = jnp.asarray(_spread(own), x0s.dtype)
        steps = self.batch_steps(tau0s)  # the batch's rollouts stop together
        roll = jax.vmap(jax.vmap(lambda x, t, s: self.rollout(params, x, t, s, tau_opp, steps=steps), (None, None, 0)),
                        (0, 0, 0))
        worst = -jnp.inf if self.perspective == "control" else jnp.inf

        def iteration(carry, k):
            mu, best_seq, best_J, sigma = carry
            draw = lambda rk: jax.random.normal(jax.random.fold_in(rk, k), (N - 1, H, m), x0s.dtype)
            noise = jax.vmap(draw)(row_keys) * sigma
            cand = jax.vmap(jax.vmap(jax.vmap(own.clip)))(mu[:, None] + noise)
            cand = jnp.concatenate([best_seq[:, None], cand], axis=1)  # elitist: incumbent is sample 0
            J = roll(x0s, tau0s, cand)  # (M, N)
            idx = jnp.argmax(J, axis=1) if self.perspective == "control" else jnp.argmin(J, axis=1)
            J_k = jnp.take_along_axis(J, idx[:, None], axis=1)[:, 0]
            seq_k = jnp.take_along_axis(cand, idx[:, None, None, None], axis=1)[:, 0]
            improve = self._better(J_k, best_J)
            best_J = jnp.where(improve, J_k, best_J)
            best_seq = jnp.where(improve[:, None, None], seq_k, best_seq)
            if self.mode == "sbmpc":
                mu = best_seq
            else:
                sign = 1.0 if self.perspective == "control" else -1.0
                score = sign * (J - best_J[:, None]) / self.temperature
                score = jnp.where(jnp.isfinite(score), score, -1e30)
                w = jax.nn.softmax(score, axis=1)
                mu = jax.vmap(own.clip)(jnp.einsum("mn,mnhk->mhk", w, cand).reshape(-1, m)).reshape(M, H, m)
            return (mu, best_seq, best_J, sigma * self.std_decay), None

        mu0 = jnp.broadcast_to(centre, (M, H, m)) if init is None else jax.vmap(jax.vmap(own.clip))(init)
        carry0 = (mu0, mu0, jnp.full((M,), worst, x0s.dtype), spread)
        (mu, best_seq, best_J, _), _ = jax.lax.scan(iteration, carry0, jnp.arange(self.iterations))
        return best_seq, best_J

    @cached_property
    def compiled_labels(self):
        return jax.jit(self.labels)

    def sharded_labels(self, mesh):
        """``labels`` compiled for ``mesh``: start states (and their indices) split across its devices,
        labels gathered (replicated outputs)."""
        cache = self.__dict__.setdefault("_sharded_labels", {})
        if mesh not in cache:
            from madr import parallel as par

            cache[mesh] = par.jit(self.labels, mesh, 6, sharded_args=(2, 3, 5))
        return cache[mesh]

    def labels(self, params, key, x0s, tau0s, tau_opp, index=None) -> Labels:
        """Value labels for a batch of start states (padded: (M (H+1),) with ``valid``, or (M,));
        ``index``: the starts' indices for their noise (``solve``)."""
        init = None
        if self.warm_start == "policy":
            steps = self.batch_steps(tau0s, extra=2)
            init = jax.vmap(lambda x, t: self.policy_sequence(params, x, t, tau_opp, steps))(x0s, tau0s)
        best_seq, best_J = self.solve(params, key, x0s, tau0s, tau_opp, init, index)
        if not self.trajectory_labels:
            return Labels(x0s, tau0s, best_J, jnp.ones_like(best_J, bool))
        steps = self.batch_steps(tau0s)
        _, lab = jax.vmap(lambda x, t, s: self.rollout(params, x, t, s, tau_opp, True, steps))(x0s, tau0s, best_seq)
        flat = lambda a: a.reshape((-1,) + a.shape[2:])
        return Labels(flat(lab.xs), flat(lab.taus), flat(lab.values), flat(lab.valid))


def uniform_starts(system, keys, n: int, tau_max: float, dt: float):
    """``n`` start states uniform in the sampling box (key ``keys[0]``), times-to-go uniform on the
    dt lattice in [0, tau_max] (``keys[1]``)."""
    k_x, k_t = keys
    x0 = system.sample_states(k_x, n)
    max_steps = int(np.floor(tau_max / dt + 1e-6))
    return x0, jax.random.randint(k_t, (n,), 0, max_steps + 1).astype(x0.dtype) * dt


def generate_dataset(mpc: MPC, params, key, n_starts: int, tau_max: float, tau_opp: float,
                     chunk: int = 500, mesh=None, starts=None, progress=None) -> dict[str, np.ndarray]:
    """Labels from ``n_starts`` start states: ``starts = (x0, tau0)`` if given, else ``uniform_starts``;
    ``progress(done)`` is called after each chunk with the number of start states labelled so far.

    Runs the compiled MPC on fixed-size chunks (the last padded) of the starts sorted by
    time-to-go, so that a chunk's rollouts stop at the end of its own longest game rather than the
    dataset's; each start's noise is keyed by its index (``MPC.solve``), so the labels do not depend
    on ``chunk`` or the sorting (up to float rounding). Returns the valid labels as numpy arrays
    ``xs``, ``taus``, ``values``, start by start in the starts' order. With a ``mesh``
    (``madr.parallel``) each chunk's starts are split across its devices (padded to a multiple of
    their number) and the labels gathered; the dataset is the one-device dataset up to float rounding.
    """
    k_x, k_t, k_mpc = jax.random.split(key, 3)
    if starts is None:
        x0, tau0 = uniform_starts(mpc.system, (k_x, k_t), n_starts, tau_max, mpc.dt)
    else:
        x0, tau0 = (jnp.asarray(a, jnp.float32) for a in starts)
        if x0.shape[0] != n_starts or tau0.shape != (n_starts,):
            raise ValueError(f"starts must be {n_starts} states and times-to-go, got {x0.shape} and {tau0.shape}")
    chunk = min(chunk, n_starts)
    rows = chunk if mesh is None else -(-chunk // mesh.size) * mesh.size  # rounded up to the devices
    if mesh is None:
        fn = mpc.compiled_labels
    else:
        from madr import parallel as par

        params = par.put(params, mesh)
        sharded = mpc.sharded_labels(mesh)

        def fn(params, k, x0c, tau0c, tau_opp, ic):
            split = lambda a: par.put(np.asarray(a), mesh, sharded=True)
            return sharded(params, par.put(k, mesh), split(x0c), split(tau0c), tau_opp, split(ic))
    order = np.argsort(np.asarray(tau0), kind="stable")
    total = -(-n_starts // chunk) * chunk
    # Sorted starts, then padding (the last start again, under indices no real start has) up to whole chunks
    # of ``rows``; each chunk's extra rows for the devices are padding too.
    index = np.concatenate([order, np.arange(n_starts, total)]).astype(np.int32)
    source = np.where(index < n_starts, index, order[-1])
    x_sorted, t_sorted = np.asarray(x0)[source], np.asarray(tau0)[source]
    per_start = {"xs": [], "taus": [], "values": [], "valid": []}
    tau_opp = jnp.asarray(tau_opp, jnp.float32)
    extra = rows - chunk
    for k in range(0, total, chunk):
        sl = slice(k, k + chunk)
        xc, tc, ic = (np.concatenate([a[sl], np.repeat(a[sl][-1:], extra, 0)]) for a in (x_sorted, t_sorted, index))
        if extra:
            ic[chunk:] = total + np.arange(extra)  # indices of no real start
        lab = fn(params, k_mpc, xc, tc, tau_opp, ic)
        per = np.asarray(lab.valid).size // rows
        for name, a in zip(("xs", "taus", "values", "valid"), lab):
            a = np.asarray(a)
            per_start[name].append(a.reshape((rows, per) + a.shape[1:])[:chunk])
        if progress is not None:
            progress(min(k + chunk, n_starts))
    back = np.empty(n_starts, np.int64)
    back[order] = np.arange(n_starts)  # sorted position of each start
    out = {name: np.concatenate(v)[:n_starts][back] for name, v in per_start.items()}
    valid = out.pop("valid")
    return {name: a[valid] for name, a in out.items()}
