"""Whole-box truth: recovery and false-safe shares are exact where the answer is known; a grid serves every system
with its reduced game; the wall-free Dubins game has the presets of the walled one."""
import numpy as np
import pytest

from madr.evaluate.brt import check_grid_matches
from madr.evaluate.truth import share_metrics, truth_coverage, whole_box
from madr.grid import solve_game
from madr.systems import Integrator1D, make_system
from madr.training.config import config_from_dict, load_preset


class ExactValue:
    """The closed-form integrator value as a 'learned' value: the oracle for the shares."""

    def __init__(self, system, shift: float = 0.0):
        self.system, self.shift = system, shift
        self.config = config_from_dict({"system": "integrator1d"})

    def value(self, xs, taus):
        return self.system.exact_value(xs, taus) + self.shift


def test_share_metrics_on_counted_points():
    v_grid = np.array([-1.0, -0.1, 0.1, 0.3, 0.6, 2.0, 3.0, 0.4])  # safe: 6 of 8; band (0, 0.5]: 0.1, 0.3, 0.4
    v_learned = np.array([0.5, -1.0, 0.2, -0.2, 0.9, 1.0, 0.05, 0.15])
    m = share_metrics(v_learned, v_grid, delta=0.1)
    assert m["true_safe_share"] == 6 / 8 and m["band_share"] == 3 / 8
    assert m["certified_share"] == 5 / 8  # 0.5, 0.2, 0.9, 1.0, 0.15
    assert m["certified_false_safe"] == 1 / 8  # the -1.0 state, learned 0.5
    assert m["recovery"] == pytest.approx(4 / 6)  # 0.1, 0.6, 2.0, 0.4 of the six safe ones
    assert m["boundary_recovery"] == pytest.approx(2 / 3)  # 0.1 and 0.4 of the band's three
    assert m["uncorrected_recovery"] == pytest.approx(5 / 6)  # all safe ones but the 0.3 state (learned -0.2)
    assert m["uncorrected_false_safe"] == 1 / 8


def test_whole_box_shares_match_the_closed_form_integrator():
    """x uniform in [-2, 2], tau = 1: V = |x| - 1 (d_max - u_max = 0.5, radius 0.5). Truly safe |x| > 1 (share
    1/2); V >= 0.2 is |x| >= 1.2 (share 0.4, recovery 0.8); the band 1 < |x| <= 1.5 (share 1/4) holds 1.2..1.5
    of it (boundary recovery 0.6); nothing certified is unsafe."""
    s = Integrator1D()
    grid = solve_game(s, 401, [0.0, 1.0], progress=False)
    m = whole_box(ExactValue(s), grid, 1.0, 0.2, n=200_000, seed=3)
    assert m["exact"] and m["outside_grid_share"] == 0.0
    se = 0.5 / np.sqrt(200_000)
    assert abs(m["true_safe_share"] - 0.5) < 5 * se and abs(m["certified_share"] - 0.4) < 5 * se
    assert abs(m["recovery"] - 0.8) < 0.01 and abs(m["boundary_recovery"] - 0.6) < 0.01
    assert m["certified_false_safe"] < 1e-3
    # an optimistic value (shifted up by 0.3) certifies unsafe states at delta 0.2: |x| in [0.9, 1]
    m = whole_box(ExactValue(s, shift=0.3), grid, 1.0, 0.2, n=200_000, seed=3)
    assert abs(m["certified_false_safe"] - 0.05) < 5 * se and m["recovery"] == pytest.approx(1.0)


def test_one_lifted_grid_serves_both_dubins_games_and_is_truth_only_without_walls():
    walls = make_system("dubins6d", horizon=0.2)
    free = make_system("dubins6d_nowalls", horizon=0.2)
    grid = solve_game(walls, 15, [0.0, 0.2], reduction_options={"extent": 2.0}, spec="dubins6d", progress=False)
    check_grid_matches(walls, grid)
    check_grid_matches(free, grid)  # the same relative game: accepted
    slower = make_system("dubins6d_nowalls", horizon=0.2, pursuer_speed=0.3)
    with pytest.raises(ValueError, match="different games"):
        check_grid_matches(slower, grid)
    assert truth_coverage(free, grid)[0] and not truth_coverage(walls, grid)[0]


def test_the_wall_free_game_has_the_walled_games_presets():
    for name in ("quick", "medium", "focus", "paper"):
        a, b = load_preset("dubins6d", name).to_dict(), load_preset("dubins6d_nowalls", name).to_dict()
        assert b["system"] == "dubins6d_nowalls"
        assert {k: v for k, v in a.items() if k != "system"} == {k: v for k, v in b.items() if k != "system"}
