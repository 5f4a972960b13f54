"""BRT metrics on hand-made sets, the Dubins slice mapping, and the evaluate/plot commands end to end."""
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from madr.cli import main
from madr.evaluate.brt import dubins_slice_states, set_metrics
from madr.systems import relative_pose


def test_set_metrics_on_hand_made_sets():
    grid = np.array([-1, -1, 1, 1, 1, 1, 1, 1, 1, 1.0])      # unsafe 20%
    learned = np.array([-1, -1, -1, 1, 1, 1, 1, 1, 1, 1.0])  # unsafe 30%, contains the grid's
    m = set_metrics(learned, grid)
    assert m["grid_unsafe_volume"] == pytest.approx(0.2) and m["learned_unsafe_volume"] == pytest.approx(0.3)
    assert m["iou"] == pytest.approx(7 / 8)          # safe sets: 7 shared of 8
    assert m["iou_unsafe"] == pytest.approx(2 / 3)
    assert m["false_safe"] == 0.0 and m["false_unsafe"] == pytest.approx(0.1)
    same = set_metrics(grid, grid)
    assert same["iou"] == same["iou_unsafe"] == 1.0 and same["false_safe"] == same["false_unsafe"] == 0.0
    # The paper's figures: nested safe sets give IOU = ratio of safe volumes.
    vg = np.where(np.arange(10000) < 751, -1.0, 1.0)
    vl = np.where(np.arange(10000) < 782, -1.0, 1.0)
    assert set_metrics(vl, vg)["iou"] == pytest.approx(92.18 / 92.49, abs=1e-4)
    with pytest.raises(ValueError, match="differ in size"):
        set_metrics(vl[:5], vg)


def test_dubins_slice_maps_back_to_its_relative_poses():
    for heading in (0.0, 1.0, -2.5):
        x6, rel = dubins_slice_states(7, 5, evader_heading=heading, evader_position=(0.5, -0.2))
        back = np.asarray(jax.vmap(relative_pose)(jnp.asarray(x6)))
        np.testing.assert_allclose(back[:, :2], rel[:, :2], atol=1e-5)
        np.testing.assert_allclose(np.sin(back[:, 2] - rel[:, 2]), 0, atol=1e-5)
        assert np.all(x6[:, 0] == np.float32(0.5)) and np.all(x6[:, 2] == np.float32(heading))


def test_evaluate_and_plot_brt_commands(tmp_path, capsys):
    g = tmp_path / "rel.npz"
    assert main(["grid", "dubins6d", "--grid", "21", "--times", "3", "--horizon", "0.5", "--out", str(g),
                 "--no-progress"]) == 0
    cfg = tmp_path / "c.yaml"
    cfg.write_text("model: {width: 16, depth: 1}\ntrain: {steps: 4, batch_size: 64, curriculum_steps: 4, checkpoint_every: 4}\n")
    assert main(["train", "dubins6d", "--config", str(cfg), "--out", str(tmp_path / "r"), "--no-progress"]) == 0
    capsys.readouterr()
    assert main(["evaluate", "brt", str(tmp_path / "r"), "--grid", str(g), "--json", "--n-xy", "31", "--n-psi", "8"]) == 0
    m = json.loads(capsys.readouterr().out)
    for key in ("grid_unsafe_volume", "learned_unsafe_volume", "iou", "iou_unsafe", "false_safe", "false_unsafe"):
        assert 0.0 <= m[key] <= 1.0
    assert m["tau"] == 0.5 and m["points"] == 31 * 31 * 8
    # Grid and learned both contain the capture disc (area 0.407 m^2 of 9 m^2) at least.
    assert m["grid_unsafe_volume"] > 0.03
    assert main(["evaluate", "brt", str(tmp_path / "r"), "--grid", str(g), "--tau", "0.3"]) == 2
    assert "not stored in the grid" in capsys.readouterr().err
    assert main(["plot", "brt", str(tmp_path / "r"), "--grid", str(g), "--out", str(tmp_path / "p")]) == 0
    pngs = sorted(p.name for p in (tmp_path / "p").glob("*.png"))
    assert pngs == ["brt_tau0.25.png", "brt_tau0.50.png"]
    assert (tmp_path / "p" / pngs[0]).read_bytes()[:4] == b"\x89PNG"
    # the certified level of a certificate of this checkpoint, drawn at its time-to-go only
    assert main(["verify", str(tmp_path / "r"), "--epsilon", "0.05", "--beta", "0.01", "--n", "300", "--calibration",
                 "100", "--tau", "0.5", "--dt", "0.1", "--no-progress", "--out", str(tmp_path / "v")]) in (0, 1)
    cert = tmp_path / "v" / "verify.json"
    delta = json.loads(cert.read_text())["delta"]
    capsys.readouterr()
    assert main(["plot", "brt", str(tmp_path / "r"), "--grid", str(g), "--out", str(tmp_path / "pc"),
                 "--certificate", str(cert)]) == 0
    for name in pngs:  # only the 0.5 s figure carries the level
        same = (tmp_path / "pc" / name).read_bytes() == (tmp_path / "p" / name).read_bytes()
        assert same == (name == "brt_tau0.25.png"), (name, delta)
    bad = tmp_path / "bad.json"
    for record, msg in (({**json.loads(cert.read_text()), "tau": 0.3}, "not stored in the grid"),
                        ({**json.loads(cert.read_text()), "params_sha256": "f" * 64}, "certifies other parameters"),
                        ({**json.loads(cert.read_text()), "tau": None}, "must be numbers")):
        bad.write_text(json.dumps(record))
        assert main(["plot", "brt", str(tmp_path / "r"), "--grid", str(g), "--out", str(tmp_path / "pb"),
                     "--certificate", str(bad)]) == 2
        err = capsys.readouterr().err.strip()
        assert msg in err and len(err.splitlines()) == 1 and not (tmp_path / "pb").exists()


def test_slice_lattice_counts_area_without_edge_bias():
    """A disc of radius 1 m in the [-1.5, 1.5]^2 slice covers pi / 9 of it. The cell-centred lattice's
    point count estimates that to lattice accuracy; a lattice with points on both edges (linspace,
    the old slice) is low by about 1 - (120 / 121)^2 = 1.6%, because the edge half-cells count in full."""
    _, rel = dubins_slice_states(121, 1)
    inside = np.hypot(rel[:, 0], rel[:, 1]) <= 1.0
    assert abs(inside.mean() - np.pi / 9) < 2e-3, inside.mean()  # lattice error at the rim, either sign
    xr = np.linspace(-1.5, 1.5, 121)
    X, Y = np.meshgrid(xr, xr, indexing="ij")
    old = np.mean(np.hypot(X, Y) <= 1.0)
    assert np.pi / 9 - old > 4e-3  # the bias this lattice removes: the test can fail
    assert np.all(np.abs(rel[:, :2]) < 1.5) and np.allclose(np.unique(rel[:, 0])[[0, -1]], [-1.5 + 1.5 / 121, 1.5 - 1.5 / 121])
