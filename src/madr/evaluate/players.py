"""Players by name, for matchups, game figures and scripts.

``make_players(names, side, system, grid, runs)`` turns names into policies
(``madr.policies``): ``dp`` and ``dp-walls`` (the grid value's gradient),
``madr``, ``mpc``, ``vanilla``, ``isaacs`` (a run of that method in
``runs``), ``madr-follow`` (pursuer; a madr avoid run and a follow run),
``online-mpc`` (re-plans every step with a learned avoid value), ``zero``
and ``random``; ``<name>-lookahead`` for ``dp``, ``dp-walls``, ``madr``,
``mpc`` and ``vanilla`` plays that value by one-step minimax lookahead
(``policies.lookahead_policy``, hold ``LOOKAHEAD_HOLD`` s) instead of its
gradient. Runs are found by their checkpoint's method and objective.
Problems are ``PlayerError`` with a one-line message.
"""
from __future__ import annotations

from madr import policies as P
from madr.learned import LearnedValue
from madr.policies import LOOKAHEAD_HOLD
from madr.training.method import METHODS

RUN_PLAYERS = tuple(METHODS)  # a training method's name plays its run in ``runs``
LOOKAHEAD_BASES = ("dp", "dp-walls", "madr", "mpc", "vanilla")
PLAYERS = ("dp", "dp-walls", *RUN_PLAYERS, "madr-follow", "online-mpc", "zero", "random",
           *(f"{b}-lookahead" for b in LOOKAHEAD_BASES))


class PlayerError(ValueError):
    """A player that cannot be built from what was given; one line."""


def find_run(runs, method: str, objective: str = "avoid"):
    for tv in runs:
        if tv.config.method == method and tv.config.objective == objective:
            return tv
    have = ", ".join(f"{tv.config.method}/{tv.config.objective}" for tv in runs) or "none"
    raise PlayerError(f"player {method} needs a run with method {method} and objective {objective} in `runs` "
                      f"(have: {have})")


def make_player(name: str, side: str, system, grid=None, runs=(), eps: float = 0.02, dt: float = 0.05,
                seed: int = 0, log=None):
    """One policy ``(xs, t) -> inputs`` for ``side`` ("evader" = control u, "pursuer" = disturbance d)."""
    if name.endswith("-lookahead") and name.removesuffix("-lookahead") in LOOKAHEAD_BASES:
        return _lookahead_player(name.removesuffix("-lookahead"), side, system, grid, runs)
    if name in ("dp", "dp-walls"):
        if grid is None:
            raise PlayerError(f"player {name} needs `grid`")
        try:
            return P.grid_player(system, grid, side, walls=name == "dp-walls")
        except ValueError as exc:
            raise PlayerError(f"player {name}: {exc}") from None
    if name in RUN_PLAYERS:
        return P.value_player(find_run(runs, name), side)
    if name == "madr-follow":
        if side != "pursuer":
            raise PlayerError("madr-follow is a pursuer")
        follow = next((tv for tv in runs if tv.config.objective == "follow"), None)
        if follow is None:
            raise PlayerError("player madr-follow needs a run with objective follow in `runs`")
        return P.follow_pursuer(system, find_run(runs, "madr"), follow, eps)
    if name == "online-mpc":
        src = next((tv for tv in runs if tv.config.objective == "avoid" and isinstance(tv, LearnedValue)), None)
        if src is None:
            raise PlayerError("player online-mpc needs a learned-value avoid run (not isaacs) in `runs`")
        player = P.mpc_player(src, side, dt=dt)
        if log:
            log(f"online-mpc ({side}): {player.budget} value gradients per state per step, from the "
                f"{src.config.method} run")
        return player
    if name == "zero":
        return P.constant_player(system, side)
    if name == "random":
        return P.random_player(system, side, seed, dt)
    raise PlayerError(f"unknown player {name!r} (allowed: {', '.join(PLAYERS)})")


def _lookahead_player(base: str, side: str, system, grid, runs):
    try:
        if base in ("dp", "dp-walls"):
            if grid is None:
                raise PlayerError(f"player {base}-lookahead needs `grid`")
            return P.grid_lookahead_player(system, grid, side, LOOKAHEAD_HOLD, walls=base == "dp-walls")
        tv = find_run(runs, base)
        if not isinstance(tv, LearnedValue):
            raise PlayerError(f"player {base}-lookahead needs a learned value")
        return P.value_lookahead_player(tv, side, LOOKAHEAD_HOLD)
    except PlayerError:
        raise
    except ValueError as exc:
        raise PlayerError(f"player {base}-lookahead: {exc}") from None


def run_pursuer(trained, path, time_to_go="full", game_duration=None):
    """``(policy, run)``: player II of the run at ``path`` (its value's ``d*``, or an ISAACS disturbance's
    mean action), refused (``ValueError``) unless that run plays the same game as ``trained``. The run is
    opened with ``trained``'s own system object, so nothing it records is built or imported."""
    from madr.training import RunDirError, load_value

    try:
        other = load_value(path, system=trained.system)
    except RunDirError as exc:
        raise ValueError(f"adversary run {path}: {exc}") from None
    return P.value_player(other, "pursuer", time_to_go, game_duration), other


def make_players(names, side: str, system, grid=None, runs=(), **kwargs) -> dict:
    """``{name: policy}`` for each name, in order."""
    return {name: make_player(name, side, system, grid, runs, **kwargs) for name in names}
