"""The paper's reward terms against values computed by hand."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from psto_mj.tasks.config import RewardConfig
from psto_mj.tasks.rewards import dense_terms, total_reward

CFG = RewardConfig(d_des=3.0, sigma_coord=1.5, d_safety=1.0)


def test_pursuit_is_mean_plus_min_closing_speed():
    pos = np.array([[0.0, 0.0], [0.0, 4.0]])
    vel = np.array([[0.8, 0.0], [0.0, 0.0]])
    evader, evel = np.array([4.0, 0.0]), np.array([1.0, 0.0])
    t = dense_terms(pos, vel, evader, evel, np.full(2, np.inf), CFG)
    # u_0e = (1, 0): v_0 = (0.8 - 1.0) = -0.2; u_1e = (1, -1)/sqrt2: v_1 = (0 - 1)/sqrt2
    v = np.array([-0.2, -1 / np.sqrt(2)])
    assert t["pursuit"] == pytest.approx(v.mean() + v.min())


def test_coordination_gaussian_and_formation_angle():
    pos = np.array([[0.0, 0.0], [0.0, 4.0]])
    evader = np.array([4.0, 0.0])
    t = dense_terms(pos, np.zeros((2, 2)), evader, np.zeros(2), np.full(2, np.inf), CFG)
    assert t["coordination"] == pytest.approx(np.exp(-((4.0 - 3.0) ** 2) / (2 * 1.5**2)))
    # Pursuer 0: teammate direction (0, 1), evader direction (1, 0): 90 deg.
    # Pursuer 1: teammate direction (0, -1), evader direction (1, -1)/sqrt2: 45 deg.
    assert t["formation"] == pytest.approx(np.mean([np.pi / 2, np.pi / 4]))
    three = np.array([[0.0, 0.0], [3.0, 0.0], [0.0, 4.0]])
    t3 = dense_terms(three, np.zeros((3, 2)), evader, np.zeros(2), np.full(3, np.inf), CFG)
    assert t3["coordination"] == pytest.approx(np.exp(-(((3 + 4 + 5) / 3 - 3.0) ** 2) / (2 * 1.5**2)))


def test_the_formation_angle_at_the_evader_pays_for_flanking_and_the_paper_s_for_trailing():
    evader = np.array([0.0, 0.0])
    flank = np.array([[-2.0, 0.0], [2.0, 0.0]])  # either side of the evader
    abreast = np.array([[-2.0, -0.5], [-2.0, 0.5]])  # side by side, behind it
    at_evader = dataclasses.replace(CFG, formation="evader")

    def formation(pos, cfg):
        return dense_terms(pos, np.zeros((2, 2)), evader, np.zeros(2), np.full(2, np.inf), cfg)["formation"]

    assert formation(flank, at_evader) == pytest.approx(np.pi)
    assert formation(flank, CFG) == pytest.approx(0.0)  # the paper's: the teammate is beyond the evader
    # Abreast at 2 m behind, 1 m apart: the evader sees them 2 atan(0.25) apart, each pursuer
    # sees its teammate at 90 deg - atan(0.25) from the evader.
    assert formation(abreast, at_evader) == pytest.approx(2 * np.arctan(0.25))
    assert formation(abreast, CFG) == pytest.approx(np.pi / 2 - np.arctan(0.25))
    # Three pursuers at 120 deg: each one's closest teammate is 120 deg away at the evader.
    ring = 2.0 * np.array([[np.cos(a), np.sin(a)] for a in 0.1 + np.arange(3) * 2 * np.pi / 3])
    t = dense_terms(ring, np.zeros((3, 2)), evader, np.zeros(2), np.full(3, np.inf), at_evader)
    assert t["formation"] == pytest.approx(2 * np.pi / 3)
    with pytest.raises(ValueError, match="formation"):
        dataclasses.replace(CFG, formation="ring")


def test_single_pursuer_has_no_team_terms():
    t = dense_terms(
        np.zeros((1, 2)), np.zeros((1, 2)), np.array([2.0, 0.0]), np.zeros(2), np.array([5.0]), CFG
    )
    assert t["coordination"] == 0.0 and t["formation"] == 0.0


def test_safety_log_barrier():
    min_range = np.array([0.5, 2.0, 0.0])
    t = dense_terms(np.zeros((3, 2)) + [[0, 0], [0, 5], [5, 0]], np.zeros((3, 2)), np.array([9.0, 9.0]),
                    np.zeros(2), min_range, CFG)  # fmt: skip
    assert t["safety"] == pytest.approx((np.log(0.5) + 0.0 + np.log(1e-3)) / 3)
    assert dense_terms(np.zeros((1, 2)), np.zeros((1, 2)), np.ones(2), np.zeros(2), np.array([np.inf]), CFG)[
        "safety"
    ] == pytest.approx(0.0)


def test_total_reward_weights_and_sparse_terms():
    cfg = RewardConfig(
        w_pursuit=2.0, w_coord=0.5, w_form=0.25, w_safety=3.0, w_time=0.1, capture=7.0, collision=-9.0
    )
    terms = {"pursuit": 1.0, "coordination": 0.4, "formation": 2.0, "safety": -0.5, "time": -1.0}
    dense = 2.0 + 0.2 + 0.5 - 1.5 - 0.1
    assert total_reward(terms, "running", cfg) == pytest.approx(dense)
    assert total_reward(terms, "capture", cfg) == pytest.approx(dense + 7.0)
    assert total_reward(terms, "collision", cfg) == pytest.approx(dense - 9.0)
    assert total_reward(terms, "escape", cfg) == pytest.approx(dense + cfg.escape)
    assert total_reward(terms, "timeout", cfg) == pytest.approx(dense + cfg.timeout)
