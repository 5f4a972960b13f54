"""Users' own systems: registry, import paths, entry points, hooks, provenance, unequal Dubins players."""
import ast
import re
import sys
import textwrap
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from madr.grid import lifted_value, solve_game
from madr.systems import (
    Dubins6D, DubinsRelative3D, SystemSpecError, fingerprint, game_difference, make_system, register_system,
    relative_pose,
)
from madr.systems.registry import _REGISTERED
from madr.training import RunDirError, load_value, train
from madr.training.config import ConfigError, config_from_dict

SRC = Path(__file__).resolve().parents[1] / "src" / "madr"

USER_MODULE = textwrap.dedent('''
    import jax.numpy as jnp
    from madr.sets import Box
    from madr.systems import System

    class Slider(System):
        """1D: x' = u + d, u in [-a, a], d in [-b, b], l = |x| - r."""
        name = "slider"

        def __init__(self, a: float = 1.0, b: float = 0.5, r: float = 0.2):
            self.r = r
            self._setup(state_names=("x",), control_set=Box([-a], [a]), disturbance_set=Box([-b], [b]),
                        sampling_box=Box([-2.0], [2.0]), horizon=1.0)

        def f(self, x):
            return jnp.zeros(1, x.dtype)

        def g(self, x):
            return jnp.ones((1, 1), x.dtype)

        def w(self, x):
            return jnp.ones((1, 1), x.dtype)

        def boundary(self, x):
            return jnp.abs(x[0]) - self.r

    def make(**kw):
        return Slider(**kw)
''')


@pytest.fixture
def user_module(tmp_path, monkeypatch):
    (tmp_path / "usergames.py").write_text(USER_MODULE)
    monkeypatch.syspath_prepend(str(tmp_path))
    sys.modules.pop("usergames", None)
    yield "usergames"
    sys.modules.pop("usergames", None)


def tiny(system, **kw):
    return config_from_dict({"system": system, "model": {"width": 16, "depth": 2, "omega0": 10.0},
                             "train": {"steps": 20, "batch_size": 128, "lr": 1e-3, "curriculum_steps": 10,
                                       "checkpoint_every": 10, "log_every": 5}, **kw})


# ----- unequal Dubins players: the relative reduction is exact ----------------------------------------------
def test_relative_reduction_matches_6d_dynamics_for_unequal_players():
    """d/dt relative_pose(x6) along the 6D dynamics equals the 3D relative dynamics, for random inputs."""
    game = Dubins6D(arena=None, evader_speed=0.4, pursuer_speed=0.7, evader_max_turn=1.3, pursuer_max_turn=2.2)
    red = game.reduction()
    rel = red.system
    assert isinstance(rel, DubinsRelative3D)
    assert rel.control_set.hi[0] == pytest.approx(1.3) and rel.disturbance_set.hi[0] == pytest.approx(2.2)
    rng = np.random.default_rng(0)
    for _ in range(20):
        x6 = jnp.asarray(rng.uniform([-2, -2, -np.pi, -2, -2, -np.pi], [2, 2, np.pi, 2, 2, np.pi]), jnp.float32)
        u = jnp.asarray(rng.uniform(-1.3, 1.3, 1), jnp.float32)
        d = jnp.asarray(rng.uniform(-2.2, 2.2, 1), jnp.float32)
        _, dr = jax.jvp(red.lift, (x6,), (game.dynamics(x6, u, d),))
        np.testing.assert_allclose(dr, rel.dynamics(red.lift(x6), u, d), rtol=1e-4, atol=1e-5)
        assert float(rel.boundary(red.lift(x6))) == pytest.approx(float(game.boundary(x6)), abs=1e-5)


def test_dubins_defaults_unchanged_and_players_separate():
    a, b = Dubins6D(), Dubins6D(evader_speed=0.5, pursuer_speed=0.5, evader_max_turn=1.9, pursuer_max_turn=1.9)
    assert game_difference(fingerprint(a), fingerprint(b)) is None
    c = make_system("dubins6d", pursuer_speed=0.6)
    assert c.evader.speed == 0.5 and c.pursuer.speed == 0.6
    assert "dynamics" in game_difference(fingerprint(a), fingerprint(c))


def test_unequal_grid_lifts_through_the_system_hook():
    game = make_system("dubins6d_nowalls", pursuer_speed=0.6, horizon=0.5)
    sol = solve_game(game, 21, [0.0, 0.5], reduction_options={"extent": 2.0}, spec="dubins6d_nowalls",
                     system_params={"pursuer_speed": 0.6, "horizon": 0.5}, progress=False)
    assert sol.settings["reduction"]["options"] == {"extent": 2.0}
    x6 = np.array([[0, 0, 0, 1.0, 0.3, 2.0], [0.5, -0.2, 1.0, 1.2, 0.8, -1.0]], np.float32)
    direct = sol.interpolate(jax.vmap(relative_pose)(jnp.asarray(x6)), -1)
    np.testing.assert_allclose(lifted_value(sol, x6, -1, game), direct, atol=1e-6)
    np.testing.assert_allclose(lifted_value(sol, x6, -1), direct, atol=1e-6)  # rebuilt from the record


# ----- registry ------------------------------------------------------------------------------------------------
def test_import_path_builds_trains_and_loads_a_user_system(user_module, tmp_path):
    spec = f"{user_module}:make"
    s = make_system(spec, b=0.25)
    assert s.disturbance_set.hi[0] == 0.25
    with pytest.raises(SystemSpecError, match="unexpected keyword argument 'c'"):
        make_system(spec, c=1)  # make(**kw) cannot be checked before the call: the call's own error, one line
    with pytest.raises(SystemSpecError, match=r"unknown parameter 'c' .*allowed: a, b, r"):
        make_system(f"{user_module}:Slider", c=1)
    cfg = tiny(spec, system_params={"b": 0.25})
    train(cfg, tmp_path / "run", progress=False)
    assert "usergames:make" in (tmp_path / "run" / "config.yaml").read_text()
    with pytest.raises(RunDirError, match="does not import code named in a file"):
        load_value(tmp_path / "run")  # a recorded import path is data: not imported unless the caller names it
    tv = load_value(tmp_path / "run", system=spec)
    assert tv.system.name == "slider" and tv.system.disturbance_set.hi[0] == 0.25
    train(cfg, tmp_path / "run", resume=True, progress=False)  # finished run: resume has nothing left to do


def test_system_object_is_recorded_by_class_and_checked_on_load(user_module, tmp_path):
    import importlib

    import yaml

    mod = importlib.import_module(user_module)
    same = mod.Slider()
    train(tiny("dubins6d"), tmp_path / "a", progress=False, system=same)
    assert yaml.safe_load((tmp_path / "a" / "config.yaml").read_text())["system"] == "usergames:Slider"
    with pytest.raises(RunDirError, match="--system usergames:Slider"):
        load_value(tmp_path / "a")
    # rebuilt in any process from the import path, once the caller names it
    assert load_value(tmp_path / "a", system="usergames:Slider").system.name == "slider"

    odd = mod.Slider(a=0.8)  # not what Slider() rebuilds: the run can only be reopened with system=
    with pytest.warns(UserWarning, match="reopen this run with system="):
        train(tiny("dubins6d"), tmp_path / "b", progress=False, system=odd)
    with pytest.raises(RunDirError, match="different game"):
        load_value(tmp_path / "b", system="usergames:Slider")
    assert load_value(tmp_path / "b", system=odd).system is odd
    with pytest.raises(RunDirError, match="different game"):
        load_value(tmp_path / "b", system=mod.Slider(a=0.5))


def test_registered_name_and_errors_are_one_line(user_module):
    import importlib

    mod = importlib.import_module(user_module)
    register_system("slider_test", mod.make)
    try:
        assert make_system("slider_test").name == "slider"
        assert config_from_dict({"system": "slider_test"}).system == "slider_test"
    finally:
        _REGISTERED.pop("slider_test")
    for spec, msg in (("nomodule_xyz:make", "cannot import module 'nomodule_xyz'"),
                      (f"{user_module}:missing", "has no attribute 'missing'"),
                      ("not_a_system", "unknown system 'not_a_system'")):
        with pytest.raises(SystemSpecError, match=msg) as exc:
            make_system(spec)
        assert "\n" not in str(exc.value)
    with pytest.raises(ConfigError, match="system must be one of"):
        config_from_dict({"system": "not_a_system"})


def test_entry_point_group_registers_installed_systems(user_module, tmp_path, monkeypatch):
    dist = tmp_path / "usergames_pkg-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: usergames-pkg\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text(f"[madr.systems]\nslider_ep = {user_module}:make\n")
    from madr.systems.registry import known_names

    assert "slider_ep" in known_names()
    assert make_system("slider_ep", r=0.3).r == 0.3


# ----- provenance ------------------------------------------------------------------------------------------------
def test_run_and_grid_of_different_games_are_refused(tmp_path):
    from madr.evaluate.brt import brt_metrics
    from madr.grid import GridSolution, solve_game

    train(tiny("integrator1d"), tmp_path / "run", progress=False)
    tv = load_value(tmp_path / "run")
    other = make_system("integrator1d", d_max=0.2)
    sol = solve_game(other, 41, [0.0, 0.5], spec="integrator1d", system_params={"d_max": 0.2}, progress=False)
    sol.save(tmp_path / "g.npz")
    with pytest.raises(ValueError, match="different games"):
        brt_metrics(tv, GridSolution.load(tmp_path / "g.npz"), tau=0.5, n_samples=1000)
    same = solve_game(tv.system, 41, [0.0, 0.5], spec="integrator1d", progress=False)
    assert brt_metrics(tv, same, tau=0.5, n_samples=1000)["points"] == 1000


# ----- structure ---------------------------------------------------------------------------------------------------
def _module_imports():
    graph = {}
    for path in SRC.rglob("*.py"):
        rel = path.relative_to(SRC.parent).with_suffix("")
        name = ".".join(rel.parts[:-1] if rel.name == "__init__" else rel.parts)
        deps = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("madr"):
                deps.add(node.module)
                deps.update(f"{node.module}.{a.name}" for a in node.names)
            elif isinstance(node, ast.Import):
                deps.update(a.name for a in node.names if a.name.startswith("madr"))
        graph[name] = deps
    modules = set(graph)
    # importing a.b.c runs the packages a and a.b first
    closed = {}
    for m, deps in graph.items():
        out = set()
        for d in deps:
            parts = d.split(".")
            for i in range(2, len(parts) + 1):
                if ".".join(parts[:i]) in modules:
                    out.add(".".join(parts[:i]))
        out.discard(m)
        closed[m] = out - {p for p in out if m.startswith(p + ".")}
    return closed


def test_no_import_cycle_in_madr():
    graph = _module_imports()
    state, stack = {}, []

    def visit(m):
        state[m] = 1
        stack.append(m)
        for d in sorted(graph.get(m, ())):
            if state.get(d) == 1:
                raise AssertionError("import cycle: " + " -> ".join(stack[stack.index(d):] + [d]))
            if d not in state:
                visit(d)
        stack.pop()
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m)


def test_no_behaviour_keyed_on_system_names():
    pattern = re.compile(r"(system|\bs|self)\.name\s*(==|!=|\bin\b)|(system|\bs|self)\.name\.startswith|"
                         r"system_name\s*(==|!=)\s*['\"]")
    hits = [f"{p.relative_to(SRC)}:{i}: {line.strip()}" for p in SRC.rglob("*.py")
            for i, line in enumerate(p.read_text().splitlines(), 1) if pattern.search(line)]
    allowed = [h for h in hits if "grid.system_name != system.name" in h]  # the old-grid name check
    assert sorted(set(hits) - set(allowed)) == []
