"""A regular (non-editable) install ships every preset as package data and finds it."""
import os
import subprocess
import sys
import zipfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def test_wheel_ships_and_finds_every_preset(tmp_path):
    shipped = sorted(str(p.relative_to(REPO / "src")) for p in (REPO / "src/madr/presets").glob("*/*.yaml"))
    assert len(shipped) >= 6
    res = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w",
                          str(tmp_path / "dist"), str(REPO)], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    wheel, = (tmp_path / "dist").glob("madr-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    assert set(shipped) <= names
    target = tmp_path / "site"
    res = subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", str(target),
                          str(wheel)], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    systems = tuple(sorted({Path(p).parts[-2] for p in shipped}))
    code = ("import madr, sys; from madr.training.config import load_preset, available_presets;"
            "assert madr.__file__.startswith(sys.argv[1]), madr.__file__;"
            f"[load_preset(s, p) for s in {systems!r} for p in available_presets(s)];"
            f"print(sorted((s, tuple(available_presets(s))) for s in {systems!r}))")
    env = {**os.environ, "PYTHONPATH": str(target)}
    res = subprocess.run([sys.executable, "-c", code, str(target)], cwd=tmp_path, env=env, capture_output=True,
                         text=True)
    assert res.returncode == 0, res.stderr
    for p in shipped:
        system, preset = Path(p).parts[-2], Path(p).stem
        assert f"'{preset}'" in res.stdout and system in res.stdout


def test_public_api_is_importable_and_light():
    """``from madr import ...`` reaches the documented names; ``import madr`` alone does not load JAX."""
    import subprocess
    import sys

    code = ("import sys, madr; assert 'jax' not in sys.modules; "
            "[getattr(madr, n) for n in madr.__all__]; "
            "from madr import System, Box, Ball, train, load_value, solve_grid, certify, simulate; "
            "from madr.refine import Refinement, refine; assert callable(refine)")
    assert subprocess.run([sys.executable, "-c", code], capture_output=True, text=True).returncode == 0
