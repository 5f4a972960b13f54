"""benchmarks/oracle_labels.py's training: its ``pde`` mode is the trainer's vanilla step to the bit, and grid
labels pull the value onto the grid's (the ceiling benchmarks/reach_avoid_oracle.py measures)."""
from __future__ import annotations

import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:  # `import benchmarks` from the repository root, however pytest was started
    sys.path.insert(0, str(ROOT))

from benchmarks.oracle_labels import train_one  # noqa: E402
from madr.grid import lifted_value, solve_grid  # noqa: E402
from madr.systems import ReachIntegrator1D  # noqa: E402
from madr.training.config import config_from_dict  # noqa: E402
from madr.training.trainer import build_model, make_optimizer, make_train_step  # noqa: E402

SYS = ReachIntegrator1D()


def _cfg(steps: int, collocation: str = "boundary"):
    return config_from_dict({"system": "reach_integrator1d", "objective": "reach_avoid", "method": "vanilla",
                             "model": {"width": 32, "depth": 2, "omega0": 10.0},
                             "train": {"steps": steps, "batch_size": 256, "lr": 1e-3, "curriculum_steps": steps // 2,
                                       "collocation": collocation, "seed": 3}})


@pytest.fixture(scope="module")
def grid():
    """The 1D game's reach-avoid grid, solved once for both tests."""
    return solve_grid(SYS, 101, np.linspace(0.0, 1.0, 5), objective="reach_avoid", progress=False)


def test_pde_mode_is_the_trainers_vanilla_step(grid):
    cfg = _cfg(20)
    _, _, ours, _, loss = train_one(cfg, grid, "pde", system=SYS)
    _, model = build_model(cfg, SYS)
    optimizer = make_optimizer(cfg.train)
    params = model.init(jax.random.PRNGKey(cfg.train.seed))
    opt_state = optimizer.init(params)
    step = make_train_step(cfg, model, optimizer)
    for k in range(cfg.train.steps):
        params, opt_state, m = step(params, opt_state, jnp.asarray(k, jnp.int32))
    for a, b in zip(jax.tree_util.tree_leaves(ours), jax.tree_util.tree_leaves(params)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert loss == float(m["loss"])


def test_grid_labels_pull_the_value_onto_the_grid(grid):
    cfg = _cfg(1000, "uniform")
    xs = jnp.asarray(SYS.sample_states(jax.random.PRNGKey(9), 2000))
    errors = {}
    for mode, pool in (("pde", None), ("oracle", None), ("oracle", 512)):
        _, model, params, _, _ = train_one(cfg, grid, mode, label_batch=256, system=SYS, label_pool=pool)
        v = model.batch_value(params, xs, jnp.full(xs.shape[0], 1.0, jnp.float32))
        errors[(mode, pool)] = float(jnp.mean(jnp.abs(v - lifted_value(grid, xs, -1, SYS))))
    assert np.isfinite(list(errors.values())).all()
    # Measured at this seed: pde 0.066, oracle 0.007, oracle from a pool of 512 0.005 (the PDE alone leaves V above
    # the target's largest margin inside the reach-avoid set: a residual-free ramp that is not the viscosity
    # solution; its sign is right).
    assert errors[("oracle", None)] < 0.3 * errors[("pde", None)], errors
    assert errors[("oracle", 512)] < 0.3 * errors[("pde", None)], errors


def test_the_grids_own_closed_loop_wins_where_the_closed_form_says(grid):
    """reach_avoid_oracle.py grid-loop: the grid value's u* against its own d* from states with V_grid > 0 reaches
    the target without touching the wall from every start the closed form puts more than one grid cell inside the
    set (|x| < 0.75 at T = 1 s), and the failures split as evaluate safety splits them."""
    from benchmarks.reach_avoid_oracle import grid_closed_loop

    loop = grid_closed_loop(SYS, grid, 400, seed=0, dt=0.01)
    x0, ok = loop["_x0"], loop["_ok"]
    assert len(x0) == 400 and (np.asarray(lifted_value(grid, x0, -1, SYS)) > 0).all()
    exact = np.asarray(SYS.exact_value(jnp.asarray(x0), 1.0))
    cell = 4.0 / 100  # the grid's spacing on [-2, 2]
    assert (exact > cell).sum() > 300 and ok[exact > cell].all(), x0[(exact > cell) & ~ok]
    assert not ok[exact < -cell].any()  # a start the truth calls lost is lost, whatever the grid claims
    assert loop["success_rate"] == ok.mean() and loop["nonfinite"] == 0
    failed = loop["failed_failure_set_first"] + loop["failed_target_not_reached"]
    assert abs(failed - (1 - loop["success_rate"])) < 1e-9
    assert abs(loop["grid_set_share"] - 0.75 * 2 / 4.0) < 0.03  # |x| < 0.75 of the box [-2, 2]
    deep = {d["margin"]: d["success_rate"] for d in loop["inside_margins"]}
    assert deep[0.1] == 1.0
    # Every start moves towards the target at 0.5 m/s or stays in it: no rollout leaves [-2, 2].
    assert loop["left_grid_domain"] == 0 and loop["success_rate_in_grid_domain"] == loop["success_rate"]


def test_grid_compare_of_a_wider_domain_agrees_on_the_box_up_to_a_cell(grid):
    """reach_avoid_oracle.py grid-compare: the box grid against one on [-3, 3] (same spacing) call the same states
    winnable except within a cell of the set's edge |x| = 0.75 (depth 0.625 in the box, the middle band); a
    reference of other stored times is refused."""
    from benchmarks.reach_avoid_oracle import compare_grids
    from madr.sets import Box

    wide = solve_grid(SYS, 151, np.linspace(0.0, 1.0, 5), objective="reach_avoid", progress=False,
                      domain=Box([-3.0], [3.0]))
    c = compare_grids(SYS, grid, wide, 4000)
    assert c["widened"] == ["x"] and c["samples"] == 4000
    cell = 0.04
    assert c["grid_only"] + c["reference_only"] <= 2 * cell / 4.0 + 0.005 and c["iou"] > 0.95
    assert abs(c["reference_set_share"] - 0.75 * 2 / 4.0) < 0.03
    bands = c["disagree_by_depth"]
    assert abs(sum(b["share_of_samples"] for b in bands) - 1.0) < 1e-9
    assert bands[0]["disagree"] == 0 and bands[2]["disagree"] == 0  # far from the set's edge they agree
    assert set(c["iou_by_tau"]) == {"0.25", "0.50", "0.75", "1.00"}
    assert c["iou_by_tau"]["1.00"] == round(c["iou"], 5)
    other = solve_grid(SYS, 101, np.linspace(0.0, 1.0, 3), objective="reach_avoid", progress=False)
    with pytest.raises(ValueError, match="not comparable"):
        compare_grids(SYS, grid, other, 100)


def test_disagreement_by_depth_places_errors_at_the_box_face_or_centre():
    """The 1D box [-2, 2], depth 1 - |x| / 2: a value positive only for |x| < 1 (depth > 1/2) against one positive
    everywhere disagrees on every state of the face band (depth < 1/3), on half of the middle band, on none of
    the centre band, always as "only the second"; with no widened dimension all states are in the last band."""
    from benchmarks.reach_avoid_oracle import disagreement_by_depth, widened_dims
    from madr.sets import Box

    x = np.linspace(-2.0, 2.0, 120_001)[:, None]
    a, b = 1.0 - np.abs(x[:, 0]), np.ones(len(x))
    face, middle, centre = disagreement_by_depth(SYS, x, [0], a, b)
    assert [round(band["share_of_samples"], 3) for band in (face, middle, centre)] == [0.333, 0.333, 0.333]
    assert face["disagree"] == 1.0 and face["only_second"] == 1.0 and face["only_first"] == 0.0
    assert abs(middle["disagree"] - 0.5) < 1e-3 and middle["only_first"] == 0.0
    assert centre["disagree"] == 0.0
    flat = disagreement_by_depth(SYS, x, [], a, b)
    assert flat[0]["disagree"] is None and flat[2]["share_of_samples"] == 1.0
    assert abs(flat[2]["disagree"] - 0.5) < 1e-3
    wide = solve_grid(SYS, 31, np.linspace(0.0, 1.0, 2), objective="reach_avoid", progress=False,
                      domain=Box([-3.0], [3.0]))
    box = solve_grid(SYS, 21, np.linspace(0.0, 1.0, 2), objective="reach_avoid", progress=False)
    assert widened_dims(SYS, wide) == [0] and widened_dims(SYS, box) == []


def test_bracket_statistics_scores_each_estimate_and_where_the_truth_lies_against_the_bracket():
    """Hand-counted on 8 states: the truth inside, above and below a bracket, the bands by |truth|, each estimate's
    mean error, mean |error| and sign agreement (set membership) against a brute-force count."""
    from benchmarks.reach_avoid_oracle import bracket_statistics

    truth = np.array([-0.3, -0.1, -0.04, -0.01, 0.01, 0.03, 0.1, 0.5])
    lower = truth - np.array([0.1, 0.1, 0.1, -0.05, 0.1, -0.02, 0.1, 0.1])  # truth below lower at 3 and 5
    upper = truth + np.array([0.1, -0.2, 0.1, 0.1, -0.03, 0.1, 0.1, 0.1])  # truth above upper at 1 and 4
    est = truth + np.array([0.02, 0.2, 0.05, -0.02, -0.02, 0.0, -0.2, 0.1])
    every, near = bracket_statistics(truth, {"e": est}, lower, upper, [("all", None), ("near", 0.05)])
    assert every["n"] == 8 and near["n"] == 4  # |truth| < 0.05: states 2, 3, 4, 5
    assert every["inside"] == 4 / 8 and every["above_upper"] == 2 / 8 and every["below_lower"] == 2 / 8
    assert near["inside"] == 1 / 4 and near["above_upper"] == 1 / 4 and near["below_lower"] == 2 / 4
    assert every["ordered"] == 7 / 8  # state 1's bracket is upside down (upper = truth - 0.2 < lower)
    e = every["estimates"]["e"]
    assert np.isclose(e["bias"], np.mean(est - truth)) and np.isclose(e["abs"], np.mean(np.abs(est - truth)))
    # sign flips: state 1 (-0.1 -> +0.1), state 2 (-0.04 -> +0.01), state 4 (+0.01 -> -0.01), state 6 (+0.1 -> -0.1)
    assert e["sign_agree"] == 4 / 8 and near["estimates"]["e"]["sign_agree"] == 2 / 4
