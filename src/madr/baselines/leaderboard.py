"""ISAACS leaderboard: the best ``k`` controller and disturbance snapshots.

At each evaluation the pool of each side is its filled board entries plus
the current actor. Every pool controller plays every pool disturbance from
the same fixed safe states; ``M[i, j]`` is the share of rollouts of
controller ``i`` against disturbance ``j`` that never reach ``l <= 0``.
Scores: a controller's is its mean safe rate over the disturbance pool
(higher is better), a disturbance's is its mean *unsafe* rate over the
controller pool (higher is better). Each board keeps the ``k`` best of its
pool (ties: the older entry stays). Training episodes draw their
disturbance from the board, or the current actor with a fixed probability.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np


def pool_scores(matrix, ctrl_mask, dstb_mask):
    """Scores of both pools from the safe-rate matrix (rows: controllers, columns: disturbances).

    Masked-out rows/columns (empty board slots) are ignored and score ``-inf``.
    """
    M = np.asarray(matrix, np.float64)
    cm, dm = np.asarray(ctrl_mask, bool), np.asarray(dstb_mask, bool)
    if not cm.any() or not dm.any():
        raise ValueError("both pools need at least one member")
    ctrl = np.where(cm, M[:, dm].mean(axis=1), -np.inf)
    dstb = np.where(dm, 1.0 - M[cm, :].mean(axis=0), -np.inf)
    return ctrl, dstb


def select_top(scores, ages, k: int) -> np.ndarray:
    """Indices of the ``k`` best finite scores, best first; ties go to the larger age (older entry)."""
    scores, ages = np.asarray(scores, np.float64), np.asarray(ages, np.float64)
    order = np.lexsort((-ages, -scores))  # primary: score descending, then age descending
    order = [i for i in order if np.isfinite(scores[i])]
    return np.asarray(order[:k], np.int64)


def sample_slots(key, n: int, filled, p_current: float):
    """Disturbance slot per episode: ``k`` (= the current actor) with probability ``p_current`` or when the
    board is empty, else a uniformly drawn filled board slot in ``0..k-1``."""
    filled = jnp.asarray(filled, bool)
    k = filled.shape[0]
    k_cur, k_slot = jax.random.split(key)
    any_filled = jnp.any(filled)
    logits = jnp.where(filled, 0.0, -jnp.inf)
    logits = jnp.where(any_filled, logits, jnp.zeros_like(logits))
    board = jax.random.categorical(k_slot, logits, shape=(n,))
    use_current = (jax.random.uniform(k_cur, (n,)) < p_current) | ~any_filled
    return jnp.where(use_current, k, board).astype(jnp.int32)


class Leaderboard:
    """``k`` slots of actor parameters (stacked along a leading axis) with scores and the round they joined."""

    def __init__(self, template, k: int):
        if k < 1:
            raise ValueError(f"leaderboard size must be >= 1, got {k}")
        self.k = k
        self.params = jax.tree_util.tree_map(lambda a: np.zeros((k,) + np.shape(a), np.asarray(a).dtype), template)
        self.filled = np.zeros(k, bool)
        self.scores = np.full(k, -np.inf)
        self.joined = np.full(k, -1, np.int64)

    def pool(self, current):
        """Stack of ``k + 1`` parameter sets (board slots, then ``current``) and the member mask."""
        stack = jax.tree_util.tree_map(lambda b, c: np.concatenate([b, np.asarray(c)[None]]), self.params, current)
        return stack, np.r_[self.filled, True]

    def update(self, current, pool_score, round_idx: int) -> bool:
        """Keep the ``k`` best of board + current by ``pool_score`` (length ``k + 1``); True if current joined."""
        stack, mask = self.pool(current)
        scores = np.where(mask, pool_score, -np.inf)
        ages = np.r_[round_idx - self.joined, -1.0]
        ages = np.where(mask, ages, -np.inf)
        keep = select_top(scores, ages, self.k)
        joined_all = np.r_[self.joined, round_idx]
        new_params = jax.tree_util.tree_map(lambda s: np.zeros_like(s[: self.k]), stack)
        new_params = jax.tree_util.tree_map(lambda z, s: _fill(z, s, keep), new_params, stack)
        self.params = new_params
        self.filled = np.arange(self.k) < len(keep)
        self.scores = np.full(self.k, -np.inf)
        self.scores[: len(keep)] = scores[keep]
        self.joined = np.full(self.k, -1, np.int64)
        self.joined[: len(keep)] = joined_all[keep]
        return bool(self.k in keep)

    def best(self):
        """Parameters of the top entry (slot 0 after an update)."""
        if not self.filled.any():
            raise ValueError("the leaderboard is empty")
        return jax.tree_util.tree_map(lambda a: a[0], self.params)

    # ----- checkpoint -------------------------------------------------------
    def state_arrays(self, prefix: str) -> dict[str, np.ndarray]:
        out = {f"{prefix}.filled": self.filled, f"{prefix}.scores": self.scores, f"{prefix}.joined": self.joined}
        for i, leaf in enumerate(jax.tree_util.tree_leaves(self.params)):
            out[f"{prefix}.p{i:04d}"] = np.asarray(leaf)
        return out

    def restore(self, arrays: dict[str, np.ndarray], prefix: str) -> None:
        leaves, treedef = jax.tree_util.tree_flatten(self.params)
        stored = [arrays[f"{prefix}.p{i:04d}"] for i in range(len(leaves))]
        for i, (a, b) in enumerate(zip(leaves, stored)):
            if a.shape != b.shape:
                raise ValueError(f"checkpoint leaderboard {prefix}[{i}]: stored {list(b.shape)}, expected {list(a.shape)}")
        self.params = jax.tree_util.tree_unflatten(treedef, stored)
        self.filled = arrays[f"{prefix}.filled"].astype(bool)
        self.scores = arrays[f"{prefix}.scores"].astype(np.float64)
        self.joined = arrays[f"{prefix}.joined"].astype(np.int64)


def _fill(zeros, stack, keep):
    out = np.array(zeros)
    out[: len(keep)] = stack[keep]
    return out
