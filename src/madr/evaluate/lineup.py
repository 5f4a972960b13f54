"""The games a matchup plays (``lineup``): the system, both sides' players and the start states.

Errors are ``ValueError``s whose message starts with the parameter at fault (``runs describe different
games: ...``); another parameter a message names is in backquotes (``needs `grid```).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

from madr.learned import require_learned_value
from madr.systems.base import System


@dataclass(frozen=True)
class Lineup:
    """What ``lineup`` set up: the ``system``, ``evaders`` and ``pursuers`` (name -> player), the start states
    ``x0`` (n, state_dim), ``which`` (how many and what they are, in words) and ``duration`` (seconds)."""

    system: System
    evaders: dict = field(repr=False)
    pursuers: dict = field(repr=False)
    x0: np.ndarray = field(repr=False)
    which: str
    duration: float


def lineup(system: str, evaders: Sequence[str], pursuers: Sequence[str], *, runs: Sequence = (), grid=None,
           protocol: str | None = None, initial_value=None, n: int = 100, seed: int = 0, eps: float = 0.02,
           dt: float = 0.05, duration: float | None = None, log: Callable[[str], None] | None = None) -> Lineup:
    """The players named in ``evaders`` and ``pursuers`` (``players.make_players``) of the game ``system`` (a
    spec the caller trusts: it builds the ``runs``' systems too) and ``n`` start states by ``protocol``
    (``matchup.initial_states``; None: the system's first). ``runs``: run directories the players come from,
    all of this game; ``grid``: a ``GridSolution`` of it (dp players, start states); ``initial_value``: a run
    directory whose learned V(x, T) picks the start states where no grid exists. ``duration``: default the
    horizon. ``log``: told what online players cost."""
    from madr.evaluate import matchup as Mt
    from madr.evaluate.brt import check_grid_matches
    from madr.evaluate.players import make_players
    from madr.systems import fingerprint, game_difference, make_system
    from madr.training import load_value

    spec, loaded = system, [load_value(r, system=system) for r in runs]
    for r, tv in zip(runs, loaded):
        if tv.config.system != spec:
            raise ValueError(f"run {r} is a {tv.config.system} run, not {spec}")
    system = loaded[0].system if loaded else make_system(spec)
    game = fingerprint(system)
    for r, tv in zip(runs, loaded):
        diff = game_difference(game, fingerprint(tv.system), ("first run", f"run {r}"))
        if diff:
            raise ValueError(f"runs describe different games: {diff}")
    if grid is not None:
        check_grid_matches(system, grid, "avoid")
    try:  # a RuntimeError here (too few start states found, an unreadable initial_value run): the request's
        players = [make_players(list(names), side, system, grid, loaded, eps=eps, dt=dt, seed=seed, log=log)
                   for names, side in ((evaders, "evader"), (pursuers, "pursuer"))]
        start_value, by = _start_value(initial_value, system, game)
        offered = system.initial_state_protocols
        if protocol == "near" and grid is None and start_value is None:
            raise ValueError(f"protocol near ({Mt.protocol_text(system, 'near')}) needs `grid`"
                             + ("" if getattr(system, "arena", None) is None else " or `initial_value` RUN"))
        if not protocol and offered and offered[0] == "near" and grid is None and start_value is None:
            raise ValueError(f"{spec}'s default initial states (near: 0 < V_DP < 0.1) need `grid`; or choose "
                             f"`protocol` {'/'.join(p for p in offered if p != 'near')}")
        x0, protocol = Mt.initial_states(system, protocol, n, seed, grid, value=start_value)
    except RuntimeError as exc:
        raise ValueError(str(exc)) from None
    return Lineup(system, *players, x0, f"{n} {Mt.protocol_text(system, protocol)}{by}",
                  duration if duration is not None else system.horizon)


def _start_value(path, system: System, game: dict):
    """The run at ``path``'s learned V(x, T) of full states, to pick start states by, and the phrase naming
    it; (None, "") without ``path``."""
    if not path:
        return None, ""
    import jax
    import jax.numpy as jnp

    from madr.systems import fingerprint, game_difference
    from madr.training import load_value

    tv = load_value(path)
    diff = game_difference(game, fingerprint(tv.system), ("the players' game", f"`initial_value` {path}"))
    if diff:
        raise ValueError(f"initial_value describes a different game: {diff}")
    require_learned_value(tv, "initial_value needs a learned value", path)
    T = system.horizon
    at_T = jax.jit(lambda xs: tv.value(xs, jnp.full(xs.shape[0], T, jnp.float32)))
    value = lambda xs: np.asarray(at_T(jnp.asarray(xs, jnp.float32)))
    return value, f" (V: {tv.config.method} run {path}, step {tv.step})"
