"""The flank angle: hand-worked configurations, and a measured episode that is the reward's."""

from __future__ import annotations

import math

import numpy as np
import pytest

from psto_mj.evaluation.flank import FlankRow, flank_angle, main, measure, table
from psto_mj.evaluation.grid import Condition


def test_flank_angle_is_pi_for_flanking_and_small_abreast():
    evader = np.zeros(2)
    assert flank_angle(np.array([[-2.0, 0.0], [2.0, 0.0]]), evader) == pytest.approx(math.pi)
    abreast = np.array([[-2.0, -0.5], [-2.0, 0.5]])
    assert flank_angle(abreast, evader) == pytest.approx(2 * math.atan(0.25))
    # At right angles around the evader, at different ranges: still 90 deg.
    assert flank_angle(np.array([[3.0, 0.0], [0.0, 1.5]]), evader) == pytest.approx(math.pi / 2)
    assert math.isnan(flank_angle(np.array([[1.0, 0.0]]), evader))


def test_measure_runs_the_evaluation_s_episodes_and_reports_a_plausible_angle():
    row = measure("janosov", Condition(1.0, 0, 2), episodes=2, seed=0, skip=5)
    assert row.episodes == 2 and sum(row.outcomes.values()) == 2
    assert 0.0 <= row.flank_deg <= 180.0
    again = measure("janosov", Condition(1.0, 0, 2), episodes=2, seed=0, skip=5)
    assert again == row  # same seed, same episodes
    text = table([row, FlankRow("x", 1, 90.0, {"timeout": 1})])
    assert "| x | 90 | 0 | 0 | 1 | 0 |" in text


def test_the_command_line_refuses_a_lone_pursuer(capsys):
    with pytest.raises(SystemExit):
        main(["--pursuers", "1"])
    assert "at least 2" in capsys.readouterr().err
