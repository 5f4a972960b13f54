"""The ISAACS baseline's own config section, ``isaacs:`` (its schema lives with the method, not the core).

Registered for the method in ``madr.training.method.METHODS``; ``madr.training.config`` builds and checks it
like the core's sections, so every run config carries it, with its defaults where a config leaves it out.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from madr.training.fields import decay, fraction, int_at_least, positive_float


@dataclass
class ISAACSConfig:
    """The ``isaacs:`` section of a run config (``--method isaacs``); ignored by the value-learning methods.

    A round: every one of ``envs`` environments takes ``env_steps`` RK4 steps of
    ``dt`` seconds (episodes end at failure or after ``episode_steps``), then
    ``updates`` gradient steps on batches of ``batch_size`` transitions. The
    first ``warmup_rounds`` play uniform random inputs and do not update. The
    discount starts at ``gamma_start`` and every ``gamma_anneal_every`` rounds
    moves 10x closer to 1 (0.9 -> 0.99 -> 0.999), capped at ``gamma_end``. The
    controller updates every ``ctrl_every``-th round; every ``eval_every``
    rounds the leaderboards (``leaderboard_size`` each) are re-ranked from a
    safe-rate matrix over ``eval_states`` states and ``eval_steps`` steps
    (0: the horizon). Episodes draw their disturbance from the board, or the
    current actor with probability ``current_dstb_prob``.

    Temperatures start at ``init_alpha`` = 0.01: one step moves the margin by
    about ``dt`` x speed, so the critic's action gaps are ~0.01-0.1, and a
    larger start (SAC's usual 1) drowns them in the entropy bonus; on the
    tiny integrator test, 0.1 with actor lr 1e-4 left the controller at
    |u| < 0.25 after 600 rounds, 0.01 with lr 1e-3 reached |u| = 0.9.
    """

    rounds: int = field(default=3000, metadata={"check": int_at_least(1)})
    envs: int = field(default=64, metadata={"check": int_at_least(1)})
    env_steps: int = field(default=8, metadata={"check": int_at_least(1)})
    updates: int = field(default=8, metadata={"check": int_at_least(1)})
    dt: float = field(default=0.05, metadata={"check": positive_float})
    episode_steps: int = field(default=100, metadata={"check": int_at_least(1)})
    warmup_rounds: int = field(default=20, metadata={"check": int_at_least(0)})
    buffer_size: int = field(default=200_000, metadata={"check": int_at_least(1)})
    batch_size: int = field(default=256, metadata={"check": int_at_least(1)})
    critic_width: int = field(default=128, metadata={"check": int_at_least(1)})
    critic_depth: int = field(default=3, metadata={"check": int_at_least(1)})
    actor_width: int = field(default=256, metadata={"check": int_at_least(1)})
    actor_depth: int = field(default=3, metadata={"check": int_at_least(1)})
    critic_lr: float = field(default=3e-4, metadata={"check": positive_float})
    actor_lr: float = field(default=1e-3, metadata={"check": positive_float})
    alpha_lr: float = field(default=1e-3, metadata={"check": positive_float})
    init_alpha: float = field(default=0.01, metadata={"check": positive_float})
    polyak: float = field(default=0.005, metadata={"check": decay})
    gamma_start: float = field(default=0.9, metadata={"check": fraction})
    gamma_end: float = field(default=0.999, metadata={"check": fraction})
    gamma_anneal_every: int = field(default=1000, metadata={"check": int_at_least(1)})
    ctrl_every: int = field(default=2, metadata={"check": int_at_least(1)})
    leaderboard_size: int = field(default=4, metadata={"check": int_at_least(1)})
    eval_every: int = field(default=250, metadata={"check": int_at_least(1)})
    eval_states: int = field(default=256, metadata={"check": int_at_least(1)})
    eval_steps: int = field(default=0, metadata={"check": int_at_least(0)})
    current_dstb_prob: float = field(default=0.5, metadata={"check": fraction})
    checkpoint_every: int = field(default=500, metadata={"check": int_at_least(1)})
    log_every: int = field(default=50, metadata={"check": int_at_least(1)})

    def problem(self, prefix: str = "isaacs.") -> str | None:
        """What the fields together do not allow (each field alone is checked by its own ``check``)."""
        if self.gamma_end < self.gamma_start:
            return f"{prefix}gamma_end ({self.gamma_end}) must be >= {prefix}gamma_start ({self.gamma_start})"
        if self.gamma_end >= 1.0:
            return f"{prefix}gamma_end must be < 1 (a discounted target), got {self.gamma_end}"
        return None
