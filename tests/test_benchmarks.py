"""The benchmark harness (benchmarks/harness) and the scripts' entry points; nothing here trains."""
from __future__ import annotations

import copy
import json
import math
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:  # `import benchmarks` from the repository root, however pytest was started
    sys.path.insert(0, str(ROOT))

from benchmarks.harness import (METHODS, difference, fmt, load_results, load_variants, mean_std,  # noqa: E402
                                percent, save_results, scale_overrides, se_mean, store)
from benchmarks.harness.variants import parse_variants  # noqa: E402

SCRIPTS = sorted(p for p in (ROOT / "benchmarks").glob("*.py") if "def main(" in p.read_text())

# benchmarks/frontier.py's VARIANTS and COMPARISONS before they became benchmarks/variants/dubins6d.yaml
# (name: (method, overrides)), copied literally: the names key existing run directories and records.
FRONTIER_VARIANTS = {
    'vanilla': ('vanilla', []),
    'vanilla-band': ('vanilla', ['train.collocation=boundary']),
    'madr': ('madr', []),
    'madr-starts': ('madr', ['mpc.start_states=boundary']),
    'madr-hinge': ('madr', ['mpc.label_loss=hinge']),
    'madr-band': ('madr', ['train.collocation=boundary']),
    'madr-focus': ('madr', ['train.collocation=boundary', 'mpc.start_states=boundary', 'mpc.label_loss=hinge']),
    'madr-focus-split': ('madr', ['train.collocation=boundary', 'mpc.start_states=boundary', 'mpc.label_loss=hinge',
                                  'mpc.dataset_size=2x', 'mpc.samples=0.5x']),
    'vanilla-band-lfeat': ('vanilla', ['train.collocation=boundary', 'model.boundary_feature=true']),
    'madr-focus-lfeat': ('madr', ['train.collocation=boundary', 'mpc.start_states=boundary', 'mpc.label_loss=hinge',
                                  'model.boundary_feature=true']),
    'madr-near-lfeat': ('madr', ['train.collocation=boundary', 'mpc.start_states=boundary',
                                 'model.boundary_feature=true']),
    'vanilla-band-lfeat-margin': ('vanilla', ['train.collocation=boundary', 'model.boundary_feature=true',
                                              'train.time_margin=0.25']),
    'madr-focus-lfeat-margin': ('madr', ['train.collocation=boundary', 'mpc.start_states=boundary',
                                         'mpc.label_loss=hinge', 'model.boundary_feature=true',
                                         'train.time_margin=0.25']),
    'madr-focus-lfeat-margin-h3s': ('madr', ['train.collocation=boundary', 'mpc.start_states=boundary',
                                             'mpc.label_loss=hinge', 'model.boundary_feature=true',
                                             'train.time_margin=0.25', 'mpc.horizon_steps=30', 'mpc.dt=0.1']),
    'madr-focus-lfeat-margin-search': ('madr', ['train.collocation=boundary', 'mpc.start_states=boundary',
                                                'mpc.label_loss=hinge', 'model.boundary_feature=true',
                                                'train.time_margin=0.25', 'mpc.samples=2x', 'mpc.iterations=2x',
                                                'mpc.dataset_size=0.25x']),
    'madr-near-lfeat-margin-search': ('madr', ['train.collocation=boundary', 'mpc.start_states=boundary',
                                               'model.boundary_feature=true', 'train.time_margin=0.25',
                                               'mpc.samples=2x', 'mpc.iterations=2x', 'mpc.dataset_size=0.25x']),
    'madr-focus-lfeat-margin-rel': ('madr', ['train.collocation=boundary', 'mpc.start_states=boundary',
                                             'mpc.label_loss=hinge', 'model.boundary_feature=true',
                                             'train.time_margin=0.25', 'model.reduction_feature=true']),
    'vanilla-band-lfeat-margin-rel': ('vanilla', ['train.collocation=boundary', 'model.boundary_feature=true',
                                                  'train.time_margin=0.25', 'model.reduction_feature=true']),
}
FRONTIER_COMPARISONS = [
    ('madr-focus', 'vanilla-band'), ('madr', 'vanilla'), ('vanilla-band', 'vanilla'), ('madr-starts', 'madr'),
    ('madr-hinge', 'madr'), ('madr-band', 'madr'), ('madr-focus', 'madr'), ('madr-focus-split', 'madr-focus'),
    ('vanilla-band-lfeat', 'vanilla-band'), ('madr-focus-lfeat', 'madr-focus'),
    ('madr-focus-lfeat', 'vanilla-band-lfeat'), ('madr-near-lfeat', 'vanilla-band-lfeat'),
    ('madr-near-lfeat', 'madr-focus-lfeat'), ('madr-focus-lfeat-margin', 'madr-focus-lfeat'),
    ('vanilla-band-lfeat-margin', 'vanilla-band-lfeat'), ('madr-focus-lfeat-margin', 'vanilla-band-lfeat-margin'),
    ('madr-focus-lfeat-margin-h3s', 'madr-focus-lfeat-margin'),
    ('madr-focus-lfeat-margin-h3s', 'vanilla-band-lfeat-margin'),
    ('madr-focus-lfeat-margin-search', 'madr-focus-lfeat-margin'),
    ('madr-focus-lfeat-margin-search', 'vanilla-band-lfeat-margin'),
    ('madr-near-lfeat-margin-search', 'madr-focus-lfeat-margin-search'),
    ('madr-near-lfeat-margin-search', 'vanilla-band-lfeat-margin'),
    ('madr-focus-lfeat-margin-rel', 'madr-focus-lfeat-margin'),
    ('vanilla-band-lfeat-margin-rel', 'vanilla-band-lfeat-margin'),
    ('madr-focus-lfeat-margin-rel', 'vanilla-band-lfeat-margin-rel'),
]


# -- variants ---------------------------------------------------------------------------------------------------

def test_variants_file_is_what_frontier_used():
    vf = load_variants("dubins6d")
    assert vf.path == ROOT / "benchmarks" / "variants" / "dubins6d.yaml"
    got = {name: (v.method, list(v.overrides)) for name, v in vf.variants.items()}
    assert got == FRONTIER_VARIANTS
    assert list(got) == list(FRONTIER_VARIANTS)  # the table's order and the figure's colours
    assert vf.comparisons == FRONTIER_COMPARISONS
    assert all(v.name == name and v.description for name, v in vf.variants.items())


def test_frontier_and_quad_seeds_read_the_variants_file():
    import benchmarks.frontier as frontier
    import benchmarks.quad_seeds as quad_seeds

    vf = load_variants(ROOT / "benchmarks" / "variants" / "dubins6d.yaml")
    assert frontier.VARIANTS == vf.variants and quad_seeds.VARIANTS == vf.variants
    assert frontier.COMPARISONS == FRONTIER_COMPARISONS
    assert [(a, b) for a, b in frontier.COMPARISONS] == FRONTIER_COMPARISONS  # unpacks as before


def test_methods_are_madrs():
    from madr.training.method import METHODS as MADR_METHODS

    assert METHODS == tuple(MADR_METHODS)


def _valid() -> dict:
    return {"variants": [{"name": "base", "method": "vanilla", "overrides": [], "description": "the baseline"},
                         {"name": "new", "method": "madr", "overrides": ["mpc.samples=2x", "train.seed=3"],
                          "description": "the candidate"}],
            "comparisons": [{"variant": "new", "against": "base"}]}


def test_parse_variants_accepts_the_minimal_file():
    vf = parse_variants(_valid(), "t.yaml")
    assert list(vf.variants) == ["base", "new"]
    assert vf.variants["new"].overrides == ("mpc.samples=2x", "train.seed=3")
    assert vf.comparisons == [("new", "base")] and vf.comparisons[0].against == "base"


def _break(change):
    def apply():
        data = copy.deepcopy(_valid())
        change(data)
        return data
    return apply


INVALID = {
    "file key": (_break(lambda d: d.update(extra=1)), r"t\.yaml: unknown key 'extra'"),
    "variant key": (_break(lambda d: d["variants"][1].update(overide=[])),
                    r"t\.yaml: variants\[1\]: unknown key 'overide' \(allowed: name, method, overrides, description\)"),
    "missing key": (_break(lambda d: d["variants"][0].pop("description")),
                    r"t\.yaml: variants\[0\]: missing key 'description'"),
    "method": (_break(lambda d: d["variants"][1].update(method="mdr")),
               r"t\.yaml: variants\[1\]\.method: unknown method 'mdr' \(allowed: vanilla, mpc, madr, isaacs\)"),
    "duplicate": (_break(lambda d: d["variants"][1].update(name="base")),
                  r"t\.yaml: variants\[1\]\.name: duplicate variant 'base' \(also variants\[0\]\)"),
    "name": (_break(lambda d: d["variants"][1].update(name="a,b")), r"t\.yaml: variants\[1\]\.name: 'a,b'"),
    "override without =": (_break(lambda d: d["variants"][1]["overrides"].append("mpc.samples")),
                           r"t\.yaml: variants\[1\]\.overrides\[2\]: 'mpc\.samples' is not FIELD=VALUE"),
    "scaled override": (_break(lambda d: d["variants"][1]["overrides"].append("mpc.samples=twox")),
                        r"t\.yaml: variants\[1\]\.overrides\[2\]: 'mpc\.samples=twox'.*NUMBERx"),
    "overrides type": (_break(lambda d: d["variants"][0].update(overrides="train.seed=1")),
                       r"t\.yaml: variants\[0\]\.overrides: expected a list"),
    "description": (_break(lambda d: d["variants"][0].update(description="  ")),
                    r"t\.yaml: variants\[0\]\.description: expected a non-empty string"),
    "comparison variant": (_break(lambda d: d["comparisons"].append({"variant": "nwe", "against": "base"})),
                           r"t\.yaml: comparisons\[1\]\.variant: unknown variant 'nwe'"),
    "comparison baseline": (_break(lambda d: d["comparisons"][0].update(against="bse")),
                            r"t\.yaml: comparisons\[0\]\.against: unknown variant 'bse'"),
    "comparison key": (_break(lambda d: d["comparisons"][0].update(better="new")),
                       r"t\.yaml: comparisons\[0\]: unknown key 'better' \(allowed: variant, against\)"),
    "no variants": (_break(lambda d: d.update(variants=[])), r"t\.yaml: variants: expected a non-empty list"),
}


@pytest.mark.parametrize("case", list(INVALID))
def test_parse_variants_rejects_with_one_line_naming_the_field(case):
    data, pattern = INVALID[case]
    with pytest.raises(ValueError, match=pattern) as e:
        parse_variants(data(), "t.yaml")
    assert "\n" not in str(e.value)


def test_load_variants_names_the_file(tmp_path):
    bad = tmp_path / "mine.yaml"
    bad.write_text("variants:\n  - {name: a, method: vanila, overrides: [], description: x}\ncomparisons: []\n")
    with pytest.raises(ValueError, match=r"^mine\.yaml: variants\[0\]\.method: unknown method 'vanila'"):
        load_variants(bad)
    with pytest.raises(ValueError, match=r"no such variants file \(in .*: dubins6d\)"):
        load_variants("nosuchsystem")
    bad.write_text("variants: [\n")
    with pytest.raises(ValueError, match=r"^mine\.yaml: not YAML") as e:
        load_variants(bad)
    assert "\n" not in str(e.value)


def test_scale_overrides():
    preset = {"mpc": {"samples": 50, "dataset_size": 1000, "iterations": 1, "dt": 0.05}}
    assert scale_overrides(["mpc.samples=0.5x", "mpc.dataset_size=0.25x", "mpc.dt=2x", "mpc.iterations=0.1x",
                            "train.collocation=boundary", "model.boundary_feature=true"], preset) == [
        "mpc.samples=25", "mpc.dataset_size=250", "mpc.dt=0.1", "mpc.iterations=1", "train.collocation=boundary",
        "model.boundary_feature=true"]


# -- statistics -------------------------------------------------------------------------------------------------

def test_mean_std_and_se_mean():
    m, s = mean_std([1, 2, 3, 4])
    assert m == 2.5 and s == pytest.approx(math.sqrt(5 / 3))  # squares 2.25 + 0.25 + 0.25 + 2.25 = 5, over n - 1
    assert se_mean([1, 2, 3, 4]) == pytest.approx(math.sqrt(5 / 3) / 2)
    assert se_mean([1, 2, 3, 4], 100.0) == pytest.approx(100 * math.sqrt(5 / 3) / 2)
    m, s = mean_std([0.7])
    assert m == 0.7 and math.isnan(s) and math.isnan(se_mean([0.7]))


def test_difference_of_seed_means():
    # a: mean 2, s_a^2 = 1 (n 3); b: mean 5, s_b^2 = 2 (n 2): SE = sqrt(1/3 + 2/2) = sqrt(4/3)
    d, se = difference([1, 2, 3], [4, 6])
    assert d == -3.0 and se == pytest.approx(math.sqrt(4 / 3))
    d, se = difference([0.98, 0.99], [0.97])
    assert d == pytest.approx(0.015) and math.isnan(se)


def test_fmt_and_percent():
    assert fmt(0.5, 0.25, 2) == "0.50 ± 0.25"
    assert fmt(0.5, float("nan"), 2) == "0.50"
    assert fmt(0.0123, 0.004, 2, 100) == "1.23 ± 0.40"
    assert fmt(1.26, 0.5, 1, sign=True) == "+1.3 ± 0.5" and fmt(-2.0, float("nan"), 1, sign=True) == "-2.0"
    assert percent(0.0726, 0.0017) == "7.26 ± 0.17%" and percent(0.0726) == "7.26%"
    assert percent(0.1234, 0.01, 1) == "12.3 ± 1.0%"


# -- results files ----------------------------------------------------------------------------------------------

def test_store_replaces_by_identity_and_keeps_the_others(tmp_path):
    path = tmp_path / "sub" / "r.json"
    store(path, {"system": "a", "seed": 0, "x": 1}, ("system", "seed"))
    store(path, {"system": "a", "seed": 1, "x": 2}, ("system", "seed"))
    store(path, {"system": "b", "seed": 0, "x": 3}, ("system", "seed"))
    store(path, {"system": "a", "seed": 0, "x": 4}, ("system", "seed"))  # replaces the first, appended last
    assert json.loads(path.read_text()) == [{"system": "a", "seed": 1, "x": 2}, {"system": "b", "seed": 0, "x": 3},
                                            {"system": "a", "seed": 0, "x": 4}]
    store(path, {"system": "a", "seed": 1, "x": 5, "extra": None}, ("system", "seed", "extra"))  # missing = None
    assert [r["x"] for r in json.loads(path.read_text())] == [3, 4, 5]
    assert path.with_suffix(".lock").exists() and not path.with_suffix(".tmp").exists()


def test_load_and_save_results(tmp_path):
    path = tmp_path / "d" / "results.json"
    assert load_results(path) == []
    save_results(path, [{"a": 1}])
    assert load_results(path) == [{"a": 1}] and path.read_text() == '[\n {\n  "a": 1\n }\n]\n'



def test_provenance_marks_a_record_made_from_uncommitted_code(tmp_path, monkeypatch):
    import subprocess

    import benchmarks.harness.commands as commands

    git = lambda *a: subprocess.run(["git", "-c", "user.name=t", "-c", "user.email=t@t", *a], cwd=tmp_path,
                                    check=True, capture_output=True, text=True).stdout.strip()
    (tmp_path / "src").mkdir()
    (tmp_path / "benchmarks" / "results").mkdir(parents=True)
    (tmp_path / "src" / "a.py").write_text("x = 1\n")
    (tmp_path / "benchmarks" / "results" / "r.json").write_text("[]\n")
    git("init", "-q")
    git("add", ".")
    git("commit", "-q", "-m", "one")
    monkeypatch.setattr(commands, "REPO", tmp_path)
    head = git("rev-parse", "--short=12", "HEAD")
    assert commands.provenance()["commit"] == head
    (tmp_path / "benchmarks" / "results" / "r.json").write_text("[1]\n")  # a results file the script writes
    assert commands.provenance()["commit"] == head
    (tmp_path / "src" / "a.py").write_text("x = 2\n")
    p = commands.provenance()
    assert p["commit"] == head + "-dirty" and "cores" in p["machine"] and p["jax"]

# -- the scripts ------------------------------------------------------------------------------------------------

def test_only_the_bootstrap_touches_sys_path():
    touching = [p.name for p in (ROOT / "benchmarks").rglob("*.py") if re.search(r"sys\.path\.(insert|append)|"
                                                                              r"sys\.path\[", p.read_text())]
    assert touching == ["_bootstrap.py"]


def test_old_top_level_imports_still_work():
    """A script run as a file (benchmarks/ first on sys.path) that still says `from commands import ...`."""
    code = ("from commands import MADR, REPO, sh; from results_store import store; import benchmarks.harness as h; "
            "print(REPO, sh is h.sh, store is h.store, MADR == h.MADR)")
    res = subprocess.run([sys.executable, "-c", code], cwd=ROOT / "benchmarks", capture_output=True, text=True,
                         timeout=120)
    assert res.returncode == 0, res.stderr
    assert res.stdout.split() == [str(ROOT), "True", "True", "True"]


@pytest.mark.parametrize("script", SCRIPTS, ids=[p.stem for p in SCRIPTS])
def test_script_runs_as_a_file(script):
    """`.venv/bin/python benchmarks/X.py --help` (argument parsing comes before any work; nothing trains) or, for
    a script without options, importing it as `benchmarks.X`."""
    env = {**os.environ, "JAX_PLATFORMS": "cpu"}
    if "argparse" in script.read_text():
        cmd = [sys.executable, str(script.relative_to(ROOT)), "--help"]
    else:
        cmd = [sys.executable, "-c", f"import benchmarks.{script.stem}"]
    res = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300, env=env)
    assert res.returncode == 0, res.stderr[-2000:]
    if "--help" in cmd:
        assert res.stdout.startswith("usage:"), res.stdout[:200]


@pytest.mark.parametrize("flags, line", [
    (["--set", "model.width=256"], "--set and --variant go together: name the overrides (the budget is recorded as "
                                   "BUDGET+VARIANT)"),
    (["--set", "width", "--variant", "w"], "expected FIELD=VALUE (e.g. train.lr=1e-4 or extent=2.5), got 'width'"),
    (["--set", "model.widht=256", "--variant", "w"], "config error: unknown field 'model.widht' (allowed: width, "),
    (["--modes", "pde+grid"], "--modes: each must be one of "),
    (["--n", "-5"], "--n must be >= 0 (closed-loop rollouts; 0: none) and --dt > 0 [s]; got --n -5 --dt 0.01"),
    (["--dt", "0"], "--n must be >= 0 (closed-loop rollouts; 0: none) and --dt > 0 [s]; got --n 5000 --dt 0.0"),
], ids=["set-without-variant", "not-field-value", "unknown-field", "unknown-mode", "negative-n", "zero-dt"])
def test_oracle_run_refuses_bad_flags_in_one_line_before_reading_a_grid(flags, line):
    """A grid that does not exist (3 points): the flags are refused first, nothing is trained or stored."""
    results = ROOT / "benchmarks" / "results" / "reach_avoid_oracle.json"
    before = results.read_bytes()
    res = subprocess.run([sys.executable, "benchmarks/reach_avoid_oracle.py", "run", "--system",
                          "double_integrator_goal4d", "--grid-points", "3", *flags], cwd=ROOT, capture_output=True,
                         text=True, timeout=300, env={**os.environ, "JAX_PLATFORMS": "cpu"})
    assert res.returncode == 1 and res.stdout == ""
    assert len(res.stderr.strip().splitlines()) == 1 and res.stderr.startswith(line), res.stderr
    assert results.read_bytes() == before


def test_oracle_grid_loop_refuses_bad_flags_in_one_line_before_reading_a_grid():
    results = ROOT / "benchmarks" / "results" / "reach_avoid_grid_loop.json"
    read = lambda: results.read_bytes() if results.exists() else None
    before = read()
    res = subprocess.run([sys.executable, "benchmarks/reach_avoid_oracle.py", "grid-loop", "--system",
                          "double_integrator_goal4d", "--grid-points", "3", "--dt", "0.01", "0"], cwd=ROOT,
                         capture_output=True, text=True, timeout=300, env={**os.environ, "JAX_PLATFORMS": "cpu"})
    assert res.returncode == 1 and res.stdout == ""
    assert res.stderr == "--n must be >= 1 (closed-loop rollouts) and each --dt > 0 [s]; got --n 5000 --dt 0.01 0.0\n"
    assert read() == before


def test_oracle_grid_compare_and_grid_loop_refuse_bad_flags_in_one_line_before_reading_a_grid():
    from argparse import Namespace

    from benchmarks.reach_avoid_oracle import GRID_DOMAIN, GRID_LOOP, grid_compare, grid_loop

    read = lambda p: p.read_bytes() if p.exists() else None
    before = read(GRID_DOMAIN), read(GRID_LOOP)
    with pytest.raises(SystemExit, match=r"^--samples must be >= 1 \(uniform box states\), got 0$"):
        grid_compare(Namespace(system="double_integrator_goal4d", grid_points=3, reference="x.npz", samples=0))
    with pytest.raises(SystemExit, match=r"^give --grid FILE or --grid-points N \("):
        grid_loop(Namespace(system="double_integrator_goal4d", grid_points=41, grid="x.npz", n=10, dt=[0.01],
                            seeds=[0]))
    assert (read(GRID_DOMAIN), read(GRID_LOOP)) == before


def test_a_madr_budget_is_compared_with_the_vanilla_runs_of_a_preset_alike_but_for_mpc():
    """vanilla ignores `mpc:`, so MADR's `warm` runs (hold + other MPC labels) are ranked against vanilla `hold`."""
    from benchmarks.reach_avoid import same_but_mpc

    for system in ("dubins_goal3d", "double_integrator_goal4d"):
        assert same_but_mpc(system, "hold", "warm") and same_but_mpc(system, "warm", "hold")
        assert not same_but_mpc(system, "medium", "warm")  # collocation and curriculum differ
        assert not same_but_mpc(system, "hold", "hold-11000steps")  # a budget that is no preset
        assert same_but_mpc(system, "hold+refined", "warm+refined")  # refined runs: their sources' presets
        assert not same_but_mpc(system, "hold+refined", "warm") and not same_but_mpc(system, "medium+refined",
                                                                                      "warm+refined")


def test_reach_avoid_plot_draws_the_grid_records_and_refuses_none(tmp_path, monkeypatch):
    import benchmarks.reach_avoid as ra

    rec = lambda system, method, budget, seed, iou: {"system": system, "method": method, "budget": budget,
                                                    "seed": seed, "iou": iou, "closed_loop_success": 0.97 + seed / 100,
                                                    "grid_points": 41}
    records = [rec("g4", m, b, s, 0.9 + s / 100) for m in ("madr", "vanilla") for b in ("quick", "hold")
               for s in range(3)] + [rec("g4", "madr", "warm", 0, 0.93), rec("q13", "madr", "quick", 0, None)]
    records.insert(-1, rec("g4", "madr", "warm_refresh+search100x10_steps16k", 0, 0.94))  # plotted as warm_search
    records.insert(-1, rec("g4", "mpc", "warm_refresh+search100x10_steps16k", 0, 0.95))  # a third method
    monkeypatch.setattr(ra, "RESULTS", tmp_path / "reach_avoid.json")
    ra.RESULTS.write_text(json.dumps(records))
    out = ra.plot()
    assert out == tmp_path / "reach_avoid.png" and out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    ra.RESULTS.write_text(json.dumps(records[-1:]))  # no grid: nothing to draw
    with pytest.raises(SystemExit, match="holds no grid-game records"):
        ra.plot()


def test_reach_avoid_converge_plot_draws_grids_and_runs_and_refuses_a_system_without_grid_rows(tmp_path, monkeypatch):
    from argparse import Namespace

    import benchmarks.reach_avoid as ra

    grid = lambda n, ref, iou: {"system": "g4", "objective": "reach_avoid", "compared": f"grid{n}",
                                "reference": f"grid{ref}", "iou": iou, "set_share": 0.40 + n / 1000,
                                "reference_set_share": 0.40 + ref / 1000, "samples": 200_000}
    run = lambda method, seed, ref, iou: {"system": "g4", "objective": "reach_avoid",
                                          "compared": f"g4-{method}-warm_long-s{seed}", "reference": f"grid{ref}",
                                          "iou": iou, "set_share": 0.45, "reference_set_share": 0.40 + ref / 1000,
                                          "method": method, "budget": "warm_refresh+search100x10_steps24k",
                                          "run_seed": seed, "samples": 200_000}
    rows = [grid(41, 61, 0.979), grid(51, 61, 0.991)] + [run(m, s, ref, 0.93 + s / 100) for m in ("madr", "mpc")
                                                         for s in range(3) for ref in (41, 61)]
    monkeypatch.setattr(ra, "CONVERGENCE", tmp_path / "reach_avoid_grid_convergence.json")
    ra.CONVERGENCE.write_text(json.dumps(rows))
    out = ra.converge_plot(Namespace(system="g4"))
    assert out == tmp_path / "reach_avoid_grid_convergence_g4.png" and out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(SystemExit, match="no grid-against-grid rows of q13"):
        ra.converge_plot(Namespace(system="q13"))


def test_reach_avoid_converge_table_gives_means_by_reference_and_paired_differences_from_madr(tmp_path, monkeypatch):
    from argparse import Namespace

    import benchmarks.reach_avoid as ra

    budget = "warm_refresh+search100x10_steps24k"
    run = lambda method, seed, ref, iou: {"system": "g4", "objective": "reach_avoid", "compared":
                                          f"g4-{method}-{budget}-s{seed}", "reference": f"grid{ref}", "iou": iou,
                                          "false_safe": 0.02, "false_unsafe": 0.01, "set_share": 0.45,
                                          "reference_set_share": 0.44, "method": method, "budget": budget,
                                          "run_seed": seed, "samples": 200_000}
    grid = {"system": "g4", "objective": "reach_avoid", "compared": "grid41", "reference": "grid61", "iou": 0.979,
            "false_safe": 0.0011, "false_unsafe": 0.0085, "set_share": 0.4391, "reference_set_share": 0.4465}
    madr, mpc = (0.93, 0.94, 0.95), (0.95, 0.96, 0.98)  # differences 0.02, 0.02, 0.03: mean 0.0233, SE 0.0033
    rows = [grid] + [run("madr", s, 61, madr[s]) for s in range(3)] + [run("mpc", s, 61, mpc[s]) for s in range(3)]
    rows += [run("vanilla", 0, 61, 0.87)]  # one seed: a row, but no paired difference
    monkeypatch.setattr(ra, "CONVERGENCE", tmp_path / "reach_avoid_grid_convergence.json")
    ra.CONVERGENCE.write_text(json.dumps(rows))
    lines = ra.converge_table(Namespace(system="g4"))
    assert "| grid41 | grid61 | - | 0.9790 | 0.11 | 0.85 | 43.91 | 44.65 |" in lines
    assert f"| madr, {budget} | grid61 | 3 | 0.9400 +- 0.0100 | 2.00 | 1.00 | 45.00 | 44.00 |" in lines
    assert f"| vanilla, {budget} | grid61 | 1 | 0.8700 | 2.00 | 1.00 | 45.00 | 44.00 |" in lines
    paired = [line for line in lines if " - madr IOU = " in line]
    assert paired == [f"g4 {budget} against grid61: mpc - madr IOU = +0.0233 (SE 0.0033, paired over seeds 0, 1, 2)"]
    with pytest.raises(SystemExit, match="holds no rows of q13"):
        ra.converge_table(Namespace(system="q13"))


def test_reach_avoid_difference_is_the_mean_gap_with_the_standard_error_of_independent_means():
    from benchmarks.reach_avoid import _difference

    # var(ddof=1) of (1, 2, 3) is 1 and of (0, 2) is 2: SE = sqrt(1/3 + 2/2) = 1.1547
    assert _difference([1, 2, 3], [0, 2], "IOU", 4) == "IOU = +1.0000 (SE 1.1547)"
    assert _difference([0.5], [0.25, 0.75], "x", 2) == "x = +0.00 (SE nan)"  # one seed: no standard error


def test_reach_avoid_won_share_is_set_share_times_success_and_the_no_grid_summary_ranks_by_it():
    from benchmarks.reach_avoid import nogrid_summary, won_share

    def rec(method, seed, share, ok, ok_mpc):
        return {"system": "quadrotor13d_goal", "method": method, "budget": "quick", "seed": seed, "grid_points": 0,
                "value_set_share": share, "closed_loop_success": ok, "closed_loop_success_mpc": ok_mpc}

    records = [rec("madr", 0, 0.04, 0.5, 0.5), rec("madr", 1, 0.02, 0.5, 0.25),
               rec("vanilla", 0, 0.01, 0.8, 1.0), rec("vanilla", 1, 0.01, 0.9, 0.5)]
    assert won_share(records[1]) == pytest.approx(0.005) and won_share(records[1], "value") == pytest.approx(0.01)
    assert won_share({"value_set_share": 0.1}) is None  # no MPC rollouts: nothing to multiply
    lines = nogrid_summary(records + [dict(records[0], grid_points=41)])  # a grid record is not summarised
    madr_row = next(x for x in lines if "| madr |" in x)
    # set 3% +- 1.41, MPC success 37.5% +- 17.68, won 2% and 0.5% of the box: 1.25% +- 1.06
    assert "| 2 | 3.00% +- 1.41 | 50.00% +- 0.00 | 37.50% +- 17.68 | 1.25% +- 1.06 |" in madr_row
    gap = lines[-1]  # vanilla won 1% and 0.5%: 0.75% +- 0.35; SE of the gap sqrt(1.06^2/2 + 0.35^2/2) = 0.79
    assert "won vs MPC, % of box = +0.50 (SE 0.79)" in gap and "(2 and 2 seeds)" in gap
    assert nogrid_summary([dict(r, grid_points=41) for r in records]) == []


def test_machine_names_the_cpu_generation_that_a_float32_result_depends_on(tmp_path):
    import platform

    from benchmarks.harness.commands import machine

    info = tmp_path / "cpuinfo"
    entry = "processor\t: {}\nmodel name\t: AMD EPYC\ncpu family\t: 26\nmodel\t\t: 2\nflags\t\t: fpu {}sse2\n"
    info.write_text(entry.format(0, "avx512f ") + "\n" + entry.format(1, ""))
    assert machine(str(info)).startswith(f"{platform.machine()}, AMD EPYC (family 26, model 2, AVX-512), ")
    info.write_text(entry.format(0, "avx512vl "))  # a flag that only starts like avx512f
    assert "(family 26, model 2)," in machine(str(info))
    assert "family" not in machine(str(tmp_path / "absent"))


def test_reach_avoid_truth_summary_averages_the_certificates_against_the_grid_by_run_group():
    from benchmarks.reach_avoid import truth_summary

    def rec(seed, certified, false_safe, budget="quick"):
        return {"system": "g3", "method": "madr", "budget": budget, "seed": seed, "grid_points": 101,
                "epsilon": 1e-3, "beta": 1e-10,
                "certificate_truth": {"certified_share": certified, "true_safe_share": 0.34,
                                      "certified_recovery": certified / 0.34, "certified_false_safe": false_safe,
                                      "uncorrected_false_safe": 0.012}}

    lines = truth_summary([rec(0, 0.17, 0.0), rec(1, 0.17, 0.0004), rec(0, 0.30, 0.001, "quick+refined"),
                           {"system": "q", "method": "madr", "budget": "quick", "seed": 0, "grid_points": 0}])
    assert len(lines) == 4  # header, rule, two groups; a record without a grid certificate is left out
    row = next(x for x in lines if "| quick |" in x)
    # certified 17% both seeds, recovery 50%, false-safe 0 and 0.04% of the box: 0.020 +- 0.028, worst 0.040
    assert "| 2 | (0.001, 1e-10) | 17.00 +- 0.00% | 34.00 +- 0.00% | 50.0 +- 0.0% | 0.020 +- 0.028 (0.040) |" in row
    assert "| 1 | (0.001, 1e-10) | 30.00% |" in next(x for x in lines if "| quick+refined |" in x)
    assert truth_summary([{"system": "q", "grid_points": 0}]) == []
    failed = {**rec(2, 0.17, 0.0004), "certified": False}  # its test failed: the level it tried certifies nothing
    row = truth_summary([rec(0, 0.17, 0.0), failed])[2]
    assert "| 2 | (0.001, 1e-10) | 8.50 +- 12.02% | 34.00 +- 0.00% | 25.0 +- 35.4% | 0.000 +- 0.000 (0.000) |" in row


def test_reach_avoid_table_shows_a_failed_test_as_not_certified(tmp_path, monkeypatch, capsys):
    """A no-grid record whose every attempt failed is printed as not certified with its epsilon_hat, never as a
    certified share; a refused one as empty; a certified one with its share."""
    import benchmarks.reach_avoid as ra

    def rec(seed, **kw):
        return {"system": "q13", "method": "madr", "objective": "reach_avoid", "budget": "warm+refined", "seed": seed,
                "grid_points": 0, "iou": None, "closed_loop_success": 0.99, "closed_loop_success_mpc": 0.99,
                "closed_loop_mpc_n": 500, "value_set_share": 0.002, "uncorrected_share": 0.002, "epsilon": 1e-3,
                "beta": 1e-10, "wall_s": 400.0, **kw}

    monkeypatch.setattr(ra, "RESULTS", tmp_path / "r.json")
    ra.RESULTS.write_text(json.dumps([
        rec(0, certified=True, certified_share=0.0014, tested_share=0.0014, delta=0.06, k=0, n=25000,
            epsilon_hat=9.2e-4),
        rec(1, certified=False, certified_share=None, tested_share=0.0016, delta=0.048, k=1, n=25000,
            epsilon_hat=1.1e-3),
        rec(2, certified=False, certified_share=None, certificate_refused="madr: error: only 34 of 500,000 box "
            "samples have V >= 0.272 (share 6.80e-05); the level set is too small")]))
    ra.table(None)
    rows = {int(x.split(" | ")[3]): x for x in capsys.readouterr().out.splitlines()
            if x.startswith("| q13 | warm+refined | madr |")}
    assert "| 0.14% (0.001, 1e-10) | 0.06 | 0 / 25000 |" in rows[0]
    assert "not certified (0.001, 1e-10): epsilon_hat 0.0011 at the last level | 0.048 | 1 / 25000 |" in rows[1]
    assert "0.16" not in rows[1] and "empty (0.001, 1e-10): only 34 of 500,000" in rows[2]


def test_reach_avoid_projection_reads_a_stored_run_raw_and_projected_and_only_sign_changes_move_the_set(
        tmp_path, monkeypatch):
    """`reach_avoid.py projection` on a real tiny run of the closed-form 1D game and its real grid: the share of
    samples whose sign the projection changed is at most the share where the raw value breaks a bound, the
    projected set errors differ from the raw ones by at most that changed share (both read the same samples), and
    the `read` reading (projected value, raw gradient) has the projected set."""
    import argparse

    import numpy as np

    import benchmarks.reach_avoid as ra
    from madr.grid import solve_grid
    from madr.systems import ReachIntegrator1D
    from madr.systems.provenance import fingerprint
    from madr.training import train
    from madr.training.config import config_from_dict

    monkeypatch.setattr(ra, "ROOT", tmp_path)
    monkeypatch.setattr(ra, "PROJECTION", tmp_path / "projection.json")
    cfg = config_from_dict({"system": "reach_integrator1d", "objective": "reach_avoid", "method": "vanilla",
                            "model": {"width": 16, "depth": 2, "omega0": 10.0},
                            "train": {"steps": 300, "batch_size": 256, "lr": 1e-3, "curriculum_steps": 200,
                                      "checkpoint_every": 300, "log_every": 100, "seed": 0}})
    train(cfg, tmp_path / "reach_integrator1d-vanilla-tiny-s0", progress=False)
    system = ReachIntegrator1D()
    grid = solve_grid(system, 101, np.linspace(0.0, system.horizon, 3), objective="reach_avoid", progress=False)
    grid.settings["game"] = fingerprint(system)
    grid.save(ra.grid_path("reach_integrator1d", 101))
    ra.projection(argparse.Namespace(system="reach_integrator1d", grid_points=101, methods="vanilla", budget="tiny",
                                     seeds=[0], samples=4000, n=64, dt=0.02))
    (rec,) = json.loads(ra.PROJECTION.read_text())
    assert rec["method"] == "vanilla" and rec["budget"] == "tiny" and rec["samples"] == 4000
    assert 0 <= rec["sign_changed"] <= rec["above_l"] + rec["below_min_h_l"] <= 1
    for kind in ("false_safe", "false_unsafe"):
        assert abs(rec[f"{kind}_raw"] - rec[f"{kind}_projected"]) <= rec["sign_changed"] + 1e-9
    for name in ("raw", "projected", "read"):
        assert 0 <= rec[f"iou_{name}"] <= 1 and 0 <= rec[f"closed_loop_success_{name}"] <= 1
    # project: read reads the projected value: its set is the projected one, on the same samples
    assert (rec["iou_read"], rec["false_safe_read"]) == (rec["iou_projected"], rec["false_safe_projected"])
    assert "projection --system reach_integrator1d" in rec["command"]
    with pytest.raises(SystemExit, match="is missing"):
        ra.projection(argparse.Namespace(system="reach_integrator1d", grid_points=101, methods="madr", budget="tiny",
                                         seeds=[0], samples=4000, n=64, dt=0.02))


def test_reach_avoid_refine_records_a_refined_runs_certificate_and_closed_loop(tmp_path, monkeypatch):
    """`reach_avoid.py refine` on a real optimistic run of the closed-form 1D reach-avoid game (true set 37.5% of
    the box) and its real grid: one record, budget `tiny+refined`, with the rounds (each against the grid), the
    refined value's closed loop and a certificate at (1e-3, 1e-10) from a seed the refinement did not use, naming
    the reach-avoid event, its certified set scored against the grid."""
    import argparse

    import numpy as np

    import benchmarks.reach_avoid as ra
    from madr.grid import solve_grid
    from madr.systems import ReachIntegrator1D
    from madr.systems.provenance import fingerprint
    from madr.training import train
    from madr.training.config import config_from_dict

    monkeypatch.setattr(ra, "ROOT", tmp_path)
    monkeypatch.setattr(ra, "RESULTS", tmp_path / "reach_avoid.json")
    cfg = config_from_dict({"system": "reach_integrator1d", "objective": "reach_avoid", "method": "vanilla",
                            "model": {"width": 32, "depth": 2, "omega0": 3.0},
                            "train": {"steps": 300, "batch_size": 512, "lr": 1e-3, "curriculum_steps": 1500,
                                      "checkpoint_every": 300, "log_every": 100, "seed": 0}})
    train(cfg, tmp_path / "reach_integrator1d-vanilla-tiny-s0", progress=False)
    system = ReachIntegrator1D()
    grid = solve_grid(system, 201, np.linspace(0.0, system.horizon, 3), objective="reach_avoid", progress=False)
    grid.settings["game"] = fingerprint(system)
    grid.save(ra.grid_path("reach_integrator1d", 201))
    args = argparse.Namespace(system="reach_integrator1d", grid_points=201, methods="vanilla", budgets="tiny", seeds=[0],
                              steps=0, set=[], variant="", samples=1000, n=500, dt=0.02, mpc_n=0, mpc_dt=0.02,
                              verify=True, verify_n=25_000, labels="outcome", mpc_labels=True, rounds=2,
                              steps_per_round=200, calibration=3000, min_gain=0.002, patience=2)
    ra.refine(args)
    (rec,) = json.loads(ra.RESULTS.read_text())
    assert rec["budget"] == "tiny+refined" and rec["refined_from"] == "reach_integrator1d-vanilla-tiny-s0"
    rounds = rec["refine"]["rounds"]
    assert rounds[0]["k"] > 0 and rounds[-1]["certified_share"] > rounds[0]["certified_share"]
    assert rec["refine"]["settings"]["labels"] == "outcome" and rec["refine"]["settings"]["n"] == 25_000
    assert rec["refine"]["settings"]["mpc_labels"] is True
    assert rec["certified"] and (rec["epsilon"], rec["beta"]) == (1e-3, 1e-10) and "g < 0" in rec["certificate_event"]
    assert abs(rec["certified_share"] - 0.375) < 0.02
    # against the grid (the closed form up to a cell): the certified set is the truth's, each round logged against it
    t = rec["certificate_truth"]
    assert t["exact"] and abs(t["true_safe_share"] - 0.375) < 0.01 and t["n"] == args.samples
    assert t["certified_false_safe"] <= 0.01 and t["certified_recovery"] >= 0.95
    assert rounds[0]["truth"]["uncorrected_false_safe"] > 0.02  # the optimistic start claims what it cannot reach
    assert rounds[-1]["truth"]["certified_false_safe"] <= 0.01
    assert 0 < rec["iou"] <= 1
    assert "d*" in rec["adversary"] and "optimal control" in rec["controller"]
    assert 0.9 <= rec["closed_loop_success"] <= 1 and rec["closed_loop_nonfinite"] == 0
    assert any(" refine " in c for c in rec["commands"]) and not any("--seed" in c for c in rec["commands"]
                                                                     if " verify " in c)
    with pytest.raises(SystemExit, match="belong to run"):
        ra.refine(argparse.Namespace(**{**vars(args), "set": ["train.lr=1e-4"], "variant": "x"}))
    with pytest.raises(SystemExit, match="holds no finished run"):
        ra.refine(argparse.Namespace(**{**vars(args), "budgets": "other"}))
    with pytest.raises(SystemExit, match="vanilla makes no MPC labels"):
        ra.refine(argparse.Namespace(**{**vars(args), "mpc_labels": False}))
    # the same refined value certified again from fresh draws: one record per draw, each its own certificate
    monkeypatch.setattr(ra, "SPREAD", tmp_path / "spread.json")
    again = argparse.Namespace(**{**vars(args), "budgets": "tiny+refined", "verify_seeds": [101, 102]})
    ra.certificate_spread(again)
    drawn = json.loads(ra.SPREAD.read_text())
    assert [r["verify_seed"] for r in drawn] == [101, 102] and all(r["certified"] for r in drawn)
    assert all(abs(r["certified_share"] - 0.375) < 0.02 and r["attempts_used"] >= 1 for r in drawn)
    assert all(" verify " in r["command"] and "--seed 10" in r["command"] for r in drawn)
    assert (tmp_path / "reach_integrator1d-vanilla-tiny-s0-refined" / "verify-seed101" / "verify.json").is_file()
    with pytest.raises(SystemExit, match="drew this refined run's training data"):  # a seed the refinement used
        ra.certificate_spread(argparse.Namespace(**{**vars(again), "verify_seeds": [0]}))


def test_certificate_spread_table_counts_a_refusal_as_nothing_certified(tmp_path, monkeypatch, capsys):
    """Hand records: per run its shares by draw; per group the mean over runs, the mean spread of one run's draws and
    the spread of the runs' means; a refused certificate (a set too small to test) and one not certified count 0."""
    import benchmarks.reach_avoid as ra

    assert ra.run_path("q", "madr", "warm+refined-nompc", 2).name == "q-madr-warm-s2-refined-nompc"
    assert ra.run_path("q", "madr", "a+b_c+refined", 0).name == "q-madr-a+b_c-s0-refined"
    assert ra.run_path("q", "vanilla", "quick", 1).name == "q-vanilla-quick-s1"

    def rec(seed, vs, share, **kw):
        return {"system": "q", "method": "madr", "budget": "warm+refined", "seed": seed, "verify_seed": vs,
                "certified": share is not None, "certified_share": share, "delta": 0.1, "attempts_used": 1, **kw}

    monkeypatch.setattr(ra, "SPREAD", tmp_path / "spread.json")
    ra.SPREAD.write_text(json.dumps([rec(0, 101, 0.002), rec(0, 102, 0.004),
                                     rec(1, 101, None, certificate_refused="madr: error: only 3 ..."),
                                     rec(1, 102, None)]))
    out = ra.certificate_spread_table()
    assert "| q | madr | warm+refined | 0 | 0.2000 (s101), 0.4000 (s102) | 0.1, 0.1 | 1, 1 |" in out
    assert "refused (s101), not certified (s102)" in out[4]
    # runs' means 0.3 and 0; one run's sd: 0.1414 (seed 0) and 0 (seed 1), mean 0.0707; sd of the means 0.2121
    assert out[-1] == "| q | madr | warm+refined | 2 x 2 | 0.1500 | 0.0707 | 0.2121 |"
