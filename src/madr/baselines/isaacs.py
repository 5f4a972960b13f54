"""ISAACS: iterative soft adversarial actor-critic for safety (Hsu, Nguyen, Fisac, L4DC 2023).

A zero-sum soft actor-critic on the discounted safety Bellman equation,
trained on batched environments built from any madr ``System`` (its f, g, w,
l and RK4 step ``madr.integrate.integrate``):

* twin critic ``Q_i(s, u, d)``; target, with ``l = l(s)`` of the stored state,
  ``y = (1 - gamma) l + gamma min(l, min_i Q_i'(s', u', d'))`` and
  ``y = l`` where ``l <= 0`` (failure: the episode ends after that transition);
  ``u' ~ pi_u(s')``, ``d' ~ pi_d(s')``, ``Q'`` the Polyak-averaged target
  critic. No entropy term enters the target: it is a margin, not a return;
* controller ``pi_u`` (player I) **maximises** Q, disturbance ``pi_d``
  (player II) **minimises** it; both tanh-Gaussian with learned temperatures
  (target entropy ``-m``). Each player is pessimistic about the twin:
  the controller's loss uses ``min_i Q_i``, the disturbance's ``max_i Q_i``;
* the discount anneals 0.9 -> 0.99 -> 0.999 (``gamma_schedule``), the
  controller updates every ``ctrl_every``-th round, and the best
  controllers and disturbances sit on leaderboards (``leaderboard.py``)
  ranked by a safe-rate matrix; training episodes draw their disturbance
  from the board.

Value estimate: ``V(s) = min_i Q_i(s, mean u(s), mean d(s))`` with the
leaderboards' best actors; it has no time-to-go (an infinite-horizon,
discounted quantity), so ``value(xs, taus)`` ignores ``taus``. Inputs are
chosen in cube coordinates ``y`` in (-1, 1)^m and mapped onto the input
sets by ``sac.cube_to_set``; the critic sees ``y``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import optax

from madr.batching import rejection_sample
from madr.baselines.leaderboard import Leaderboard, pool_scores, sample_slots
from madr.baselines.sac import (
    cube_to_set, gaussian_head, mlp_apply, mlp_init, sample_tanh_gaussian,
)
from madr.integrate import integrate
from madr.rollout import rollout_min_l
from madr.systems import System
from madr.training.checkpoint import restore_tree
from madr.baselines.isaacs_config import ISAACSConfig
from madr.training.config import ConfigError, RunConfig
from madr.training.method import Method


# ----- mathematics ---------------------------------------------------------------
def safety_target(l, q_next, gamma):
    """Discounted safety Bellman target: ``(1 - gamma) l + gamma min(l, q_next)``, and ``l`` where ``l <= 0``."""
    y = (1.0 - gamma) * l + gamma * jnp.minimum(l, q_next)
    return jnp.where(l <= 0, l, y)


def gamma_schedule(round_idx: int, cfg: ISAACSConfig) -> float:
    """``1 - (1 - gamma_start) 10^-floor(round / gamma_anneal_every)``, capped at ``gamma_end``."""
    g = 1.0 - (1.0 - cfg.gamma_start) * 0.1 ** (round_idx // cfg.gamma_anneal_every)
    return float(min(g, cfg.gamma_end))


# ----- networks ------------------------------------------------------------------
@dataclass(frozen=True)
class ISAACSNets:
    """Shapes and forward passes: twin critic on (encode(s), y_u, y_d), two Gaussian actors on encode(s)."""

    system: System
    cfg: ISAACSConfig

    @property
    def obs_dim(self) -> int:
        return self.system.encoding_dim

    def init(self, key) -> dict:
        c = self.cfg
        mu, md, n = self.system.control_dim, self.system.disturbance_dim, self.obs_dim
        k1, k2, k3, k4 = jax.random.split(key, 4)
        critic_sizes = [n + mu + md] + [c.critic_width] * c.critic_depth + [1]
        critic = (mlp_init(k1, critic_sizes), mlp_init(k2, critic_sizes))
        ctrl = mlp_init(k3, [n] + [c.actor_width] * c.actor_depth + [2 * mu])
        dstb = mlp_init(k4, [n] + [c.actor_width] * c.actor_depth + [2 * md])
        log_alpha = jnp.asarray(math.log(c.init_alpha), jnp.float32)
        return {"critic": critic, "target": jax.tree_util.tree_map(jnp.array, critic), "ctrl": ctrl, "dstb": dstb,
                "log_alpha_ctrl": log_alpha, "log_alpha_dstb": log_alpha}

    def observe(self, xs):
        return jax.vmap(self.system.encode)(xs)

    def q(self, critic, obs, yu, yd):
        h = jnp.concatenate([obs, yu, yd], axis=-1)
        return mlp_apply(critic[0], h)[..., 0], mlp_apply(critic[1], h)[..., 0]

    def actor(self, params, obs):
        return gaussian_head(mlp_apply(params, obs))

    def mean_action(self, params, obs):
        return jnp.tanh(self.actor(params, obs)[0])

    def sample(self, params, obs, key):
        return sample_tanh_gaussian(key, *self.actor(params, obs))

    def control(self, y):
        return cube_to_set(self.system.control_set, y)

    def disturbance(self, y):
        return cube_to_set(self.system.disturbance_set, y)


def _optimizers(cfg: ISAACSConfig) -> dict:
    return {"critic": optax.adam(cfg.critic_lr), "ctrl": optax.adam(cfg.actor_lr), "dstb": optax.adam(cfg.actor_lr),
            "alpha_ctrl": optax.adam(cfg.alpha_lr), "alpha_dstb": optax.adam(cfg.alpha_lr)}


def _opt_init(opts: dict, learner: dict) -> dict:
    return {"critic": opts["critic"].init(learner["critic"]), "ctrl": opts["ctrl"].init(learner["ctrl"]),
            "dstb": opts["dstb"].init(learner["dstb"]), "alpha_ctrl": opts["alpha_ctrl"].init(learner["log_alpha_ctrl"]),
            "alpha_dstb": opts["alpha_dstb"].init(learner["log_alpha_dstb"])}


# ----- environments and replay ---------------------------------------------------
def empty_buffer(system: System, size: int) -> dict:
    n, mu, md = system.state_dim, system.control_dim, system.disturbance_dim
    z = lambda *s: jnp.zeros(s, jnp.float32)
    return {"x": z(size, n), "yu": z(size, mu), "yd": z(size, md), "l": z(size), "x2": z(size, n),
            "ptr": jnp.zeros((), jnp.int32), "size": jnp.zeros((), jnp.int32)}


def reset_envs(system: System, key, n: int, filled, p_current: float) -> dict:
    kx, ks = jax.random.split(key)
    return {"x": system.sample_states(kx, n), "t": jnp.zeros((n,), jnp.int32),
            "slot": sample_slots(ks, n, filled, p_current)}


def make_round(nets: ISAACSNets, cfg: ISAACSConfig):
    """Compiled ``round(learner, opt, buffer, env, dstb_pool, filled, key, gamma, explore, update, ctrl)``.

    ``dstb_pool``: stacked disturbance actors (board slots then the current one,
    whose entry is replaced by ``learner['dstb']``); ``explore``: uniform random
    inputs instead of the actors; ``update``/``ctrl``: run the gradient steps /
    include the controller's. Returns the new state and the round's metrics.
    """
    system, opts = nets.system, _optimizers(cfg)
    E, size = cfg.envs, cfg.buffer_size
    mu, md = system.control_dim, system.disturbance_dim
    step_one = jax.vmap(lambda x, u, d: integrate(system, x, u, d, cfg.dt))

    def env_step(learner, dstb_pool, filled, explore, carry, key):
        buf, env = carry
        x, t, slot = env["x"], env["t"], env["slot"]
        ku, kd, kr = jax.random.split(key, 3)
        obs = nets.observe(x)
        if explore:
            yu = jax.random.uniform(ku, (E, mu), minval=-1.0, maxval=1.0)
            yd = jax.random.uniform(kd, (E, md), minval=-1.0, maxval=1.0)
        else:
            yu, _ = nets.sample(learner["ctrl"], obs, ku)
            pool = jax.tree_util.tree_map(lambda p, c: p.at[-1].set(c), dstb_pool, learner["dstb"])
            yd_all, _ = jax.vmap(lambda p, k: nets.sample(p, obs, k))(pool, jax.random.split(kd, _slot_count(pool)))
            yd = yd_all[slot, jnp.arange(E)]
        l = system.batch_boundary(x)
        x2 = step_one(x, nets.control(yu), nets.disturbance(yd))
        finite = jnp.all(jnp.isfinite(x2), axis=-1)
        x2 = jnp.where(finite[:, None], x2, x)
        idx = (buf["ptr"] + jnp.arange(E)) % size
        buf = {**buf, "x": buf["x"].at[idx].set(x), "yu": buf["yu"].at[idx].set(yu), "yd": buf["yd"].at[idx].set(yd),
               "l": buf["l"].at[idx].set(l), "x2": buf["x2"].at[idx].set(x2),
               "ptr": (buf["ptr"] + E) % size, "size": jnp.minimum(buf["size"] + E, size)}
        done = (l <= 0) | (t + 1 >= cfg.episode_steps) | ~finite
        fresh = reset_envs(system, kr, E, filled, cfg.current_dstb_prob)
        env = {"x": jnp.where(done[:, None], fresh["x"], x2), "t": jnp.where(done, 0, t + 1),
               "slot": jnp.where(done, fresh["slot"], slot)}
        return (buf, env), (jnp.mean(l <= 0), jnp.sum(done))

    def update_step(learner, opt, buf, gamma, ctrl, key):
        kb, k2u, k2d, ku, kd, ku2, kd2 = jax.random.split(key, 7)
        i = jax.random.randint(kb, (cfg.batch_size,), 0, jnp.maximum(buf["size"], 1))
        x, yu, yd, l, x2 = buf["x"][i], buf["yu"][i], buf["yd"][i], buf["l"][i], buf["x2"][i]
        obs, obs2 = nets.observe(x), nets.observe(x2)
        yu2, _ = nets.sample(learner["ctrl"], obs2, k2u)
        yd2, _ = nets.sample(learner["dstb"], obs2, k2d)
        y = jax.lax.stop_gradient(safety_target(l, jnp.minimum(*nets.q(learner["target"], obs2, yu2, yd2)), gamma))

        def critic_loss(critic):
            q1, q2 = nets.q(critic, obs, yu, yd)
            return jnp.mean((q1 - y) ** 2) + jnp.mean((q2 - y) ** 2), jnp.mean(q1)

        (c_loss, q_mean), g = jax.value_and_grad(critic_loss, has_aux=True)(learner["critic"])
        upd, opt_c = opts["critic"].update(g, opt["critic"], learner["critic"])
        critic = optax.apply_updates(learner["critic"], upd)
        new, new_opt = {**learner, "critic": critic}, {**opt, "critic": opt_c}

        # disturbance: minimise max_i Q_i - alpha_d H(pi_d), against the current controller's draws
        yu_sg = jax.lax.stop_gradient(nets.sample(learner["ctrl"], obs, ku2)[0])
        alpha_d = jnp.exp(learner["log_alpha_dstb"])

        def dstb_loss(p):
            yd_new, logp = nets.sample(p, obs, kd)
            return jnp.mean(alpha_d * logp + jnp.maximum(*nets.q(critic, obs, yu_sg, yd_new))), logp

        (d_loss, logp_d), g = jax.value_and_grad(dstb_loss, has_aux=True)(learner["dstb"])
        upd, new_opt["dstb"] = opts["dstb"].update(g, opt["dstb"], learner["dstb"])
        new["dstb"] = optax.apply_updates(learner["dstb"], upd)
        new["log_alpha_dstb"], new_opt["alpha_dstb"] = _temperature_step(
            opts["alpha_dstb"], learner["log_alpha_dstb"], opt["alpha_dstb"], logp_d, md)

        u_loss = jnp.zeros(())
        if ctrl:
            yd_sg = jax.lax.stop_gradient(nets.sample(learner["dstb"], obs, kd2)[0])
            alpha_u = jnp.exp(learner["log_alpha_ctrl"])

            def ctrl_loss(p):
                yu_new, logp = nets.sample(p, obs, ku)
                return jnp.mean(alpha_u * logp - jnp.minimum(*nets.q(critic, obs, yu_new, yd_sg))), logp

            (u_loss, logp_u), g = jax.value_and_grad(ctrl_loss, has_aux=True)(learner["ctrl"])
            upd, new_opt["ctrl"] = opts["ctrl"].update(g, opt["ctrl"], learner["ctrl"])
            new["ctrl"] = optax.apply_updates(learner["ctrl"], upd)
            new["log_alpha_ctrl"], new_opt["alpha_ctrl"] = _temperature_step(
                opts["alpha_ctrl"], learner["log_alpha_ctrl"], opt["alpha_ctrl"], logp_u, mu)
        new["target"] = optax.incremental_update(critic, learner["target"], cfg.polyak)
        return new, new_opt, {"critic_loss": c_loss, "q_mean": q_mean, "dstb_loss": d_loss, "ctrl_loss": u_loss}

    @partial(jax.jit, static_argnames=("explore", "update", "ctrl"))
    def round_fn(learner, opt, buf, env, dstb_pool, filled, key, gamma, explore=False, update=True, ctrl=True):
        k_env, k_upd = jax.random.split(key)
        (buf, env), (fail_rate, resets) = jax.lax.scan(
            partial(env_step, learner, dstb_pool, filled, explore), (buf, env), jax.random.split(k_env, cfg.env_steps))
        metrics = {"fail_rate": jnp.mean(fail_rate), "episodes": jnp.sum(resets)}
        if update:
            def body(carry, k):
                lrn, o = carry
                lrn, o, m = update_step(lrn, o, buf, gamma, ctrl, k)
                return (lrn, o), m

            (learner, opt), m = jax.lax.scan(body, (learner, opt), jax.random.split(k_upd, cfg.updates))
            metrics.update({k: jnp.mean(v) for k, v in m.items()})
        return learner, opt, buf, env, metrics

    return round_fn


def _slot_count(tree) -> int:
    return jax.tree_util.tree_leaves(tree)[0].shape[0]


def _temperature_step(opt, log_alpha, state, logp, dim: int):
    """SAC temperature: minimise ``-log_alpha * (log pi + target_entropy)`` with target entropy ``-dim``."""
    target = jax.lax.stop_gradient(jnp.mean(logp) - dim)
    g = -target
    upd, state = opt.update(g, state, log_alpha)
    return optax.apply_updates(log_alpha, upd), state


# ----- leaderboard evaluation ----------------------------------------------------
def make_safe_rate_matrix(nets: ISAACSNets, steps: int, dt: float):
    """Compiled ``M(ctrl_pool, dstb_pool, x0)``: safe rate of every (controller, disturbance) pair, mean actions,
    ``steps`` RK4 steps of ``dt`` from the states ``x0``; l checked at every step including t = 0 (a state that
    goes non-finite is a failure)."""
    def rate(pc, pd, x0):
        control = lambda x, t: nets.control(nets.mean_action(pc, nets.observe(x)))
        adversary = lambda x, t: nets.disturbance(nets.mean_action(pd, nets.observe(x)))
        return jnp.mean(rollout_min_l(nets.system, control, adversary, steps * dt, dt)(x0) > 0)

    return jax.jit(lambda cs, ds, x0: jax.vmap(lambda pc: jax.vmap(lambda pd: rate(pc, pd, x0))(ds))(cs))


def eval_states(system: System, n: int, seed: int) -> np.ndarray:
    """``n`` fixed states with ``l > 0``, uniform in the sampling box."""
    key = jax.random.fold_in(jax.random.PRNGKey(seed), 424_242)
    draw = lambda r: np.asarray(system.sample_states(jax.random.fold_in(key, r), max(4 * n, 1024)))
    accept = lambda xs: np.asarray(system.batch_boundary(xs)) > 0
    return rejection_sample(draw, accept, n, 100, f"{system.name} states with l > 0")[0]


# ----- the method the run loop drives --------------------------------------------
class ISAACS(Method):
    """``madr train SYSTEM --method isaacs``: rounds of collection and updates, driven by ``madr.training.run``
    (same run directory, checkpoints, resume, metrics and progress bar as the value methods). One "step" in
    file names is one round."""

    unit = "round"
    desc = "isaacs"

    def __init__(self, cfg: RunConfig, system: System):
        super().__init__(cfg, system)
        if cfg.objective != "avoid":
            raise ConfigError(f"config error: method isaacs solves the avoid objective only (its critic's discounted "
                              f"safety Bellman equation has no target term); objective {cfg.objective} is not "
                              f"supported (allowed: avoid; use vanilla, mpc or madr)")
        if jax.process_count() > 1:
            raise ConfigError("config error: method isaacs runs in one process on one device (no jax.distributed)")
        ic, seed = cfg.isaacs, cfg.train.seed
        self.ic = ic
        self.total, self.log_every, self.checkpoint_every, self.keep = (
            ic.rounds, ic.log_every, ic.checkpoint_every, cfg.train.keep_checkpoints)
        self.nets = ISAACSNets(system, ic)
        self.base = jax.random.PRNGKey(seed)
        self.learner = self.nets.init(jax.random.fold_in(self.base, 1))
        self.opt = _opt_init(_optimizers(ic), self.learner)
        self.boards = {"ctrl": Leaderboard(self.learner["ctrl"], ic.leaderboard_size),
                       "dstb": Leaderboard(self.learner["dstb"], ic.leaderboard_size)}
        self.buf = empty_buffer(system, ic.buffer_size)
        self.env = reset_envs(system, jax.random.fold_in(self.base, 2), ic.envs, self.boards["dstb"].filled,
                              ic.current_dstb_prob)
        self.round_fn = make_round(self.nets, ic)
        eval_n = ic.eval_steps or max(1, round(system.horizon / ic.dt))
        self.matrix_fn = make_safe_rate_matrix(self.nets, eval_n, ic.dt)
        self.x_eval = jnp.asarray(eval_states(system, ic.eval_states, seed))
        self.per_round = ic.envs * ic.env_steps
        self.critic_loss = float("nan")
        self._board_on_device()

    # params / opt_state are what every checkpoint saves
    @property
    def params(self):
        return self.learner

    @property
    def opt_state(self):
        return self.opt

    def _board_on_device(self):  # the disturbance pool changes only when the boards are re-ranked
        pool, _ = self.boards["dstb"].pool(self.learner["dstb"])
        self.pool = jax.tree_util.tree_map(jnp.asarray, pool)
        self.filled = jnp.asarray(self.boards["dstb"].filled)

    @staticmethod
    def total_of(cfg: RunConfig) -> int:
        return cfg.isaacs.rounds

    @staticmethod
    def settings(cfg: RunConfig) -> str:
        """Rounds, environments, updates, critic and actors, seed."""
        i = cfg.isaacs
        return (f"method=isaacs rounds={i.rounds} envs={i.envs}x{i.env_steps} steps of {i.dt:g} s "
                f"updates={i.updates}x{i.batch_size} critic={i.critic_depth}x{i.critic_width} "
                f"actors={i.actor_depth}x{i.actor_width} seed={cfg.train.seed}")

    def restore(self, saved: dict) -> None:
        self.learner = restore_tree(self.learner, saved["params"], "params")
        self.opt = restore_tree(self.opt, saved["opt"], "optimiser state")
        ex = saved["extra"]
        self.buf = {k: jnp.asarray(ex[f"buffer.{k}"]) for k in self.buf}
        self.env = {k: jnp.asarray(ex[f"env.{k}"]) for k in self.env}
        for side, b in self.boards.items():
            b.restore(ex, f"board.{side}")
        self._board_on_device()

    def step(self, r: int) -> dict:
        ic = self.ic
        self.gamma = gamma_schedule(r, ic)
        warm = r < ic.warmup_rounds
        self.learner, self.opt, self.buf, self.env, m = self.round_fn(
            self.learner, self.opt, self.buf, self.env, self.pool, self.filled, jax.random.fold_in(self.base, 1000 + r),
            jnp.asarray(self.gamma, jnp.float32), explore=warm, update=not warm, ctrl=(r % ic.ctrl_every) == 0)
        m = {k: float(v) for k, v in m.items()}
        if not warm:
            self.critic_loss = m["critic_loss"]
            return {**m, "loss": self.critic_loss}
        return m

    def divergence(self, m: dict, done: int) -> str | None:
        loss = m.get("loss")
        if loss is None or math.isfinite(loss):
            return None
        return f"critic loss became {loss} at round {done}"

    def hint(self) -> str:
        return f"Try a lower isaacs.critic_lr (now {self.ic.critic_lr:g})."

    def after(self, done: int) -> list[dict]:
        if done % self.ic.eval_every == 0 or done == self.ic.rounds:
            event = _rank(self.boards, self.learner, self.matrix_fn, self.x_eval, done)
            self._board_on_device()
            return [event]
        return []

    def postfix(self, m: dict) -> dict:
        b = self.boards["ctrl"]
        return {"critic": f"{self.critic_loss:.2e}", "gamma": f"{self.gamma:.3f}",
                "alpha_u": f"{math.exp(float(self.learner['log_alpha_ctrl'])):.3f}",
                "best_safe": f"{b.scores[0]:.2f}" if b.filled.any() else "-"}

    def record(self, done: int, window: dict, m: dict) -> dict:
        ic = self.ic
        rec = {**{k: float(np.mean(v)) for k, v in window.items() if k != "loss"}, "gamma": self.gamma,
               "alpha_ctrl": math.exp(float(self.learner["log_alpha_ctrl"])),
               "alpha_dstb": math.exp(float(self.learner["log_alpha_dstb"])),
               "env_steps": done * self.per_round, "updates": max(0, done - ic.warmup_rounds) * ic.updates}
        if "critic_loss" in rec:
            rec["loss"] = rec["critic_loss"]
        return rec

    def checkpoint_meta(self, done: int) -> dict:
        return {"env_steps": done * self.per_round}

    def extra_arrays(self) -> dict:
        ex = {f"buffer.{k}": np.asarray(v) for k, v in self.buf.items()}
        ex.update({f"env.{k}": np.asarray(v) for k, v in self.env.items()})
        for side, b in self.boards.items():
            ex.update(b.state_arrays(f"board.{side}"))
        return ex

    def summary(self) -> dict:
        ic, b = self.ic, self.boards
        return {"env_steps": ic.rounds * self.per_round, "updates": max(0, ic.rounds - ic.warmup_rounds) * ic.updates,
                "leaderboard_ctrl_safe_rate": b["ctrl"].scores[b["ctrl"].filled].round(4).tolist(),
                "leaderboard_dstb_unsafe_rate": b["dstb"].scores[b["dstb"].filled].round(4).tolist()}

    @staticmethod
    def load(saved: dict, cfg: RunConfig, system: System) -> "ISAACSAgent":
        """The ``ISAACSAgent`` of ``read_checkpoint(...)`` contents."""
        nets = ISAACSNets(system, cfg.isaacs)
        learner = restore_tree(nets.init(jax.random.PRNGKey(0)), saved["params"], "params")
        boards = {}
        for side in ("ctrl", "dstb"):
            boards[side] = Leaderboard(learner[side], cfg.isaacs.leaderboard_size)
            boards[side].restore(saved["extra"], f"board.{side}")
        return ISAACSAgent(cfg, system, nets, learner, boards, saved["step"], saved["meta"])


def _rank(boards: dict, learner: dict, matrix_fn, x_eval, round_idx: int) -> dict:
    """Play every pool controller against every pool disturbance and re-rank both boards."""
    cpool, cmask = boards["ctrl"].pool(learner["ctrl"])
    dpool, dmask = boards["dstb"].pool(learner["dstb"])
    M = np.asarray(matrix_fn(cpool, dpool, x_eval))
    c_score, d_score = pool_scores(M, cmask, dmask)
    c_in = boards["ctrl"].update(learner["ctrl"], c_score, round_idx)
    d_in = boards["dstb"].update(learner["dstb"], d_score, round_idx)
    fmt = lambda a, m: [round(float(v), 4) if ok else None for v, ok in zip(a, m)]
    return {"step": round_idx, "event": "leaderboard",
            "safe_rate_matrix": [[round(float(v), 4) for v in row] for row in M],
            "ctrl_scores": fmt(c_score, cmask), "dstb_scores": fmt(d_score, dmask),
            "current_ctrl_joined": c_in, "current_dstb_joined": d_in,
            "board_ctrl_safe_rate": boards["ctrl"].scores[boards["ctrl"].filled].round(4).tolist()}


# ----- the hand-off: a loaded ISAACS run ------------------------------------------
@dataclass
class ISAACSAgent:
    """A trained ISAACS run: mean-action players and the value estimate ``min_i Q_i(s, mean u, mean d)``.

    ``which = 'best'`` uses the leaderboards' top controller and disturbance
    (the current actors while a board is still empty); ``'current'`` the last actors.
    """

    config: RunConfig
    system: System
    nets: ISAACSNets
    learner: dict
    boards: dict
    step: int
    meta: dict
    which: str = "best"

    def actor_params(self, side: str):
        key = {"evader": "ctrl", "pursuer": "dstb", "ctrl": "ctrl", "dstb": "dstb"}[side]
        board = self.boards[key]
        if self.which == "best" and board.filled.any():
            return jax.tree_util.tree_map(jnp.asarray, board.best())
        return self.learner[key]

    def policy(self, side: str):
        """Policy-protocol player ``(xs, t) -> inputs``: the actor's mean action, mapped onto the input set."""
        if side not in ("evader", "pursuer"):
            raise ValueError(f"side must be evader or pursuer; got {side!r}")
        p, nets = self.actor_params(side), self.nets
        to_set = nets.control if side == "evader" else nets.disturbance
        return lambda xs, t: to_set(nets.mean_action(p, nets.observe(xs)))

    def value(self, xs, taus=None):
        """``min_i Q_i(s, mean u(s), mean d(s))``; ``taus`` is accepted for the value interface and ignored."""
        xs = jnp.asarray(xs)
        obs = self.nets.observe(xs)
        pu, pd = self.actor_params("ctrl"), self.actor_params("dstb")
        return jnp.minimum(*self.nets.q(self.learner["critic"], obs, self.nets.mean_action(pu, obs),
                                        self.nets.mean_action(pd, obs)))
