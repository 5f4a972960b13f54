"""docs/custom_system.md runs as written, from a directory outside the repository, against the installed madr.

Code blocks: ```python file=PATH writes PATH; ```bash runs its lines with bash -e (a line starting with
``!`` must fail); ```python runs as a script. Then a resumed run reproduces the uninterrupted one, in a new
process, and --resume on a finished run changes nothing.
"""
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

DOC = Path(__file__).resolve().parents[1] / "docs" / "custom_system.md"
BLOCK = re.compile(r"^```(\w+)(?: file=(\S+))?\n(.*?)^```", re.S | re.M)


def blocks():
    return [(m.group(1), m.group(2), m.group(3)) for m in BLOCK.finditer(DOC.read_text())]


@pytest.fixture(scope="module")
def tutorial(tmp_path_factory):
    work = tmp_path_factory.mktemp("user_project")
    repo = DOC.parents[1]
    assert repo not in work.parents
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "MADR_PRESET_PATH", "MADR_CONFIG_DIR")}
    env["PATH"] = str(Path(sys.executable).parent) + os.pathsep + env.get("PATH", "")
    env["JAX_PLATFORMS"] = "cpu"
    logs = []
    for lang, path, code in blocks():
        if path:
            (work / path).parent.mkdir(parents=True, exist_ok=True)
            (work / path).write_text(code)
        elif lang == "bash":
            res = subprocess.run(["bash", "-e", "-c", code], cwd=work, env=env, capture_output=True, text=True)
            logs.append(res.stdout + res.stderr)
            assert res.returncode == 0, f"tutorial block failed:\n{code}\n{res.stdout}\n{res.stderr}"
        elif lang == "python":
            res = subprocess.run([sys.executable, "-c", code], cwd=work, env=env, capture_output=True, text=True)
            logs.append(res.stdout + res.stderr)
            assert res.returncode == 0, f"tutorial block failed:\n{code}\n{res.stderr}"
    return work, env, "\n".join(logs)


def test_tutorial_runs_outside_the_repository(tutorial):
    work, _, log = tutorial
    assert (work / "runs/boat/summary.json").is_file() and (work / "runs/chase/summary.json").is_file()
    assert list((work / "plots").glob("brt_tau*.png")) and (work / "plots/chase_games.png").is_file()
    assert (work / "matchup/capture_rate.md").is_file()
    assert "safe-set IOU" in log
    assert "madr: error: the run and the grid describe different games" in log
    # A game that is not pursuit-evasion: matchup and plot game refuse in one line, naming the missing hook.
    assert log.count("madr: error: gusty_boat declares no matchup initial states") == 2, log
    assert not (work / "boat_matchup").exists() and not (work / "plots/boat_games.png").exists()
    assert "Traceback" not in log
    assert "usergames" not in log and "mygames:GustyBoat" in (work / "runs/boat/config.yaml").read_text()
    # The reach-avoid game: trained, checked against its grid, and its closed loop reaches the dock safely.
    assert "objective: reach_avoid" in (work / "runs/dock/config.yaml").read_text()
    safety = json.loads((work / "runs/dock/safety.json").read_text())
    assert safety["objective"] == "reach_avoid" and safety["success_rate"] >= 0.95, safety
    deeper = safety["inside_margins"]  # the same rollouts from starts ever deeper inside the grid's set
    assert [d["margin"] for d in deeper] == [0.02, 0.05, 0.1]
    assert 1.0 >= deeper[0]["share"] >= deeper[1]["share"] >= deeper[2]["share"] > 0
    assert all(0.0 <= d["success_rate"] <= 1.0 for d in deeper)
    # The failures split into the failure set touched first and the target not reached, with the non-finite.
    failed = safety["failed_failure_set_first"] + safety["failed_target_not_reached"] + safety["nonfinite"] / safety["n"]
    assert min(safety["failed_failure_set_first"], safety["failed_target_not_reached"]) >= 0
    assert abs(failed - (1 - safety["success_rate"])) < 1e-9, safety
    assert "objective reach_avoid needs a target g(x)" in log and not (work / "runs/nodock").exists()


def test_user_run_resumes_bit_for_bit_in_a_new_process(tutorial):
    from madr.training.checkpoint import list_checkpoints, read_checkpoint

    work, env, _ = tutorial
    cut = work / "runs/boat_cut"
    shutil.copytree(work / "runs/boat", cut)
    (_, newest), = list_checkpoints(cut)[-1:]
    newest.unlink()
    (cut / "summary.json").unlink()
    cmd = ["madr", "train", "mygames:GustyBoat", "--preset", "tiny", "--preset-dir", "presets", "--out", str(cut),
           "--resume", "--no-progress"]
    res = subprocess.run(cmd, cwd=work, env=env, capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    a = read_checkpoint(list_checkpoints(work / "runs/boat")[-1][1])
    b = read_checkpoint(list_checkpoints(cut)[-1][1])
    assert a["step"] == b["step"] == 300
    for x, y in zip(a["params"], b["params"]):
        np.testing.assert_array_equal(x, y)
    before = (cut / "summary.json").read_bytes()
    res = subprocess.run(cmd, cwd=work, env=env, capture_output=True, text=True)
    assert res.returncode == 0 and "already finished" in res.stdout
    assert (cut / "summary.json").read_bytes() == before
