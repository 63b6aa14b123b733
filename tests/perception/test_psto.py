"""PSTO encoder against values worked out by hand from the paper's equations (Section III-B).

Default grid: 6 rows x 120 columns, azimuth bins of 3° starting at -180°, elevation bins of 5°
covering [-10°, 20°): column h = (φ + 180) // 3, row v = (θ + 10) // 5.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from psto_mj.perception.psto import PSTOConfig, encode, encode_batch, extrapolate_constant_velocity, project

CFG = PSTOConfig()


def direction(az_deg: float, el_deg: float, r: float = 1.0) -> list[float]:
    """Body-frame point at azimuth az_deg, elevation el_deg and range r."""
    az, el = math.radians(az_deg), math.radians(el_deg)
    return [r * math.cos(el) * math.cos(az), r * math.cos(el) * math.sin(az), r * math.sin(el)]


def cell(pt) -> tuple[int, int] | None:
    rows, cols, valid = project(np.array([pt], dtype=np.float64))
    return (int(rows[0]), int(cols[0])) if valid[0] else None


def nonzero_cells(channel: np.ndarray) -> dict[tuple[int, int], float]:
    return {(int(v), int(h)): float(channel[v, h]) for v, h in zip(*np.nonzero(channel), strict=True)}


# ---------------------------------------------------------------------------------------------
# Configuration


def test_config_defaults_and_derived_geometry():
    assert (CFG.rows, CFG.cols, CFG.elev_min_deg, CFG.elev_max_deg, CFG.azim_min_deg) == (
        6,
        120,
        -10,
        20,
        -180,
    )
    assert (CFG.r_max, CFG.v_evader, CFG.lambda_evader, CFG.v_teammate, CFG.lambda_teammate) == (
        10.0,
        2.0,
        0.9,
        1.0,
        0.9,
    )
    assert (CFG.horizon, CFG.step_dt) == (10, 0.1)
    assert CFG.d_azim_deg == 3.0
    assert CFG.d_elev_deg == 5.0
    assert CFG.shape == (2, 6, 120)
    az = CFG.azim_centers_rad
    assert az.shape == (120,)
    assert az[0] == pytest.approx(math.radians(-178.5))
    assert az[60] == pytest.approx(math.radians(1.5))
    assert az[119] == pytest.approx(math.radians(178.5))
    np.testing.assert_allclose(CFG.elev_centers_rad, np.radians([-7.5, -2.5, 2.5, 7.5, 12.5, 17.5]))
    with pytest.raises(ValueError):
        CFG.azim_centers_rad[0] = 0.0  # shared cached array, read-only
    with pytest.raises(dataclasses.FrozenInstanceError):
        CFG.rows = 7  # type: ignore[misc]


def test_config_centres_wrap_for_shifted_origin():
    cfg = PSTOConfig(cols=4, azim_min_deg=90.0)
    # Columns start at 90, 180, 270, 360 deg; centres 135, 225 -> -135, 315 -> -45, 405 -> 45.
    np.testing.assert_allclose(cfg.azim_centers_rad, np.radians([135.0, -135.0, -45.0, 45.0]))


@pytest.mark.parametrize(
    ("field", "value", "allowed"),
    [
        ("rows", 0, ">= 1"),
        ("rows", 2.5, "integer"),
        ("rows", True, "integer"),
        ("cols", -3, ">= 1"),
        ("cols", 40000, "<= 36000"),
        ("elev_min_deg", -90.0, "(-90, 90)"),
        ("elev_max_deg", -10.0, "(-10, 90)"),
        ("elev_max_deg", 95.0, "(-10, 90)"),
        ("azim_min_deg", math.inf, "finite"),
        ("r_max", 0.0, "a finite number > 0"),
        ("r_max", math.nan, "a finite number > 0"),
        ("v_evader", -1.0, "a finite number > 0"),
        ("lambda_evader", 0.0, "(0, 1]"),
        ("lambda_evader", 1.5, "(0, 1]"),
        ("v_teammate", 0.0, "a finite number > 0"),
        ("lambda_teammate", -0.1, "(0, 1]"),
        ("horizon", -1, ">= 0"),
        ("horizon", 2.0, "integer"),
        ("step_dt", 0.0, "(0, inf)"),
    ],
)
def test_config_validation_names_field_value_and_range(field, value, allowed):
    with pytest.raises(ValueError) as err:
        PSTOConfig(**{field: value})
    msg = str(err.value)
    assert f"PSTOConfig.{field}" in msg
    assert f"got {value!r}" in msg
    assert allowed in msg


def test_config_accepts_boundary_values():
    cfg = PSTOConfig(lambda_evader=1.0, lambda_teammate=1.0, horizon=0, rows=1, cols=1)
    assert cfg.shape == (2, 1, 1)


# ---------------------------------------------------------------------------------------------
# Projection Π (eq. 1)


@pytest.mark.parametrize(
    ("pt", "expected"),
    [
        ([1.0, 0.0, 0.0], (2, 60)),  # φ = 0: (0 + 180) / 3 = 60; θ = 0: (0 + 10) / 5 = 2
        ([0.0, 1.0, 0.0], (2, 90)),  # φ = 90: 270 / 3
        ([1.0, 1.0, 0.0], (2, 75)),  # φ = 45: 225 / 3
        ([-1.0, -1.0, 0.0], (2, 15)),  # φ = -135: 45 / 3
        ([0.0, -1.0, 0.0], (2, 30)),  # φ = -90 exactly, the start of column 30
        ([1.0, 0.0, 0.25], (4, 60)),  # θ = atan(0.25) = 14.04°: 24.04 / 5 = 4.8
        ([1.0, 0.0, -0.1], (0, 60)),  # θ = -5.71°: 4.29 / 5 = 0.86
        ([3.0, 4.0, 1.0], (4, 77)),  # φ = 53.13°: 233.13 / 3 = 77.7; θ = atan(1/5) = 11.31°: 4.26
    ],
)
def test_project_hand_points(pt, expected):
    assert cell(pt) == expected


def test_project_azimuth_plus_and_minus_180_go_to_column_0():
    assert math.atan2(-0.0, -1.0) == -math.pi and math.atan2(0.0, -1.0) == math.pi
    assert cell([-1.0, -0.0, 0.0]) == (2, 0)  # φ = -180 exactly
    assert cell([-1.0, 0.0, 0.0]) == (2, 0)  # φ = +180 wraps onto -180
    assert cell(direction(180.0, 0.0)) == (2, 0)  # sin(π) ~ 1.2e-16 > 0: "+180" up to round-off
    assert cell([-1.0, 1e-6, 0.0]) == (2, 119)  # φ = 180 - 5.7e-5 deg
    assert cell([-1.0, -1e-6, 0.0]) == (2, 0)  # φ = -180 + 5.7e-5 deg


def test_project_elevation_limits():
    assert cell(direction(0.0, -10.0)) == (0, 60)  # θ_min is inside [θ_min, θ_max)
    assert cell(direction(0.0, 20.0)) is None  # θ_max is outside
    assert cell(direction(0.0, 19.9999)) == (5, 60)
    assert cell(direction(0.0, -10.0001)) is None
    assert cell([1.0, 0.0, 1.0]) is None  # 45°
    assert cell([0.0, 0.0, 1.0]) is None  # straight up
    assert cell([0.0, 0.0, -1.0]) is None  # straight down


@pytest.mark.parametrize("r", [0.5, 1.0, 7.0])
def test_project_bin_edges(r):
    eps = 1e-6  # degrees, far above round-off, far below a bin
    assert cell(direction(3.0, 0.0, r)) == (2, 61)  # azimuth edge 3° belongs to column 61
    assert cell(direction(3.0 - eps, 0.0, r)) == (2, 60)
    assert cell(direction(3.0 + eps, 0.0, r)) == (2, 61)
    assert cell(direction(-93.0, 0.0, r)) == (2, 29)  # (-93 + 180) / 3 = 29 exactly
    assert cell(direction(-93.0 - eps, 0.0, r)) == (2, 28)
    assert cell(direction(0.0, 5.0, r)) == (3, 60)  # elevation edge 5° belongs to row 3
    assert cell(direction(0.0, 5.0 - eps, r)) == (2, 60)
    assert cell(direction(0.0, 5.0 + eps, r)) == (3, 60)
    assert cell(direction(0.0, -5.0, r)) == (1, 60)
    assert cell(direction(0.0, -5.0 - eps, r)) == (0, 60)


def test_project_drops_zero_nan_inf_and_keeps_shape():
    pts = np.array(
        [
            [[0.0, 0.0, 0.0], [np.nan, 1.0, 0.0]],
            [[np.inf, 0.0, 0.0], [2.0, 0.0, 0.0]],
        ]
    )
    rows, cols, valid = project(pts)
    assert rows.shape == cols.shape == valid.shape == (2, 2)
    np.testing.assert_array_equal(valid, [[False, False], [False, True]])
    np.testing.assert_array_equal(rows, [[-1, -1], [-1, 2]])
    np.testing.assert_array_equal(cols, [[-1, -1], [-1, 60]])
    assert cell([100.0, 0.0, 0.0]) == (2, 60)  # no range limit in Π itself


def test_project_custom_grid():
    cfg = PSTOConfig(rows=3, cols=4, elev_min_deg=-30.0, elev_max_deg=60.0, azim_min_deg=0.0)
    # Columns of 90° from 0°, rows of 30° from -30°.
    pts = np.array([[1, 0, 0], [-1, 0, 0], [0, -1, 0], [0, 1, 1.0], [1, 0, -0.5], [1, 0, 2.0]])
    rows, cols, valid = project(pts, cfg)
    np.testing.assert_array_equal(valid, [True, True, True, True, True, False])
    np.testing.assert_array_equal(cols[:5], [0, 2, 3, 1, 0])  # φ = 0, 180, 270 (= -90), 90, 0
    np.testing.assert_array_equal(rows[:5], [1, 1, 1, 2, 0])  # θ = 0, 0, 0, 45, -26.6


def test_project_matches_floor_formula_on_random_points():
    rng = np.random.default_rng(7)
    pts = rng.normal(size=(200_000, 3)) * rng.uniform(0.05, 50.0, size=(200_000, 1))
    rows, cols, valid = project(pts)
    phi = np.degrees(np.arctan2(pts[:, 1], pts[:, 0]))
    theta = np.degrees(np.arctan2(pts[:, 2], np.hypot(pts[:, 0], pts[:, 1])))
    t_col = (phi + 180.0) / 3.0
    t_row = (theta + 10.0) / 5.0
    clear = (np.abs(t_col - np.round(t_col)) > 1e-7) & (np.abs(t_row - np.round(t_row)) > 1e-7)
    assert clear.mean() > 0.999
    expect_valid = (t_row >= 0) & (t_row < 6)
    np.testing.assert_array_equal(valid[clear], expect_valid[clear])
    keep = clear & expect_valid
    np.testing.assert_array_equal(rows[keep], np.floor(t_row[keep]).astype(int))
    np.testing.assert_array_equal(cols[keep], np.floor(t_col[keep]).astype(int) % 120)


# ---------------------------------------------------------------------------------------------
# Channel 0: LiDAR proximity (eq. 2)


def test_lidar_min_range_per_cell():
    lidar = np.array(
        [
            [2.0, 0.0, 0.0],  # cell (2, 60), range 2
            [3.0, 0.01, 0.01],  # cell (2, 60), range 3.00003
            [1.5, 0.0, 0.05],  # cell (2, 60), range sqrt(2.2525) = 1.500833
            [0.0, 4.0, 0.0],  # cell (2, 90), range 4
            [0.0, 4.0, 0.5],  # cell (3, 90) (θ = 7.1°), range sqrt(16.25)
        ]
    )
    out = encode(lidar, None, None)
    assert out.shape == (2, 6, 120) and out.dtype == np.float32
    got = nonzero_cells(out[0])
    assert set(got) == {(2, 60), (2, 90), (3, 90)}
    assert got[(2, 60)] == pytest.approx(10.0 - 1.5008331019, rel=1e-6)
    assert got[(2, 90)] == pytest.approx(6.0, rel=1e-6)
    assert got[(3, 90)] == pytest.approx(10.0 - 4.0311288741, rel=1e-6)
    assert not out[1].any()


def test_lidar_channel_matches_numpy_reference_on_a_large_cloud():
    # Many chunks of the kernel, against eq. (2) written with numpy's atan2, floor and minimum.
    rng = np.random.default_rng(5)
    n = 20_000
    r, az, el = rng.uniform(0.3, 12.0, n), rng.uniform(-np.pi, np.pi, n), np.radians(rng.uniform(-15, 25, n))
    pts = np.stack([r * np.cos(el) * np.cos(az), r * np.cos(el) * np.sin(az), r * np.sin(el)], 1)
    pts = pts.astype(np.float32)
    p = pts.astype(np.float64)
    r = np.sqrt(p[:, 0] ** 2 + p[:, 1] ** 2 + p[:, 2] ** 2)
    t_col = (np.degrees(np.arctan2(p[:, 1], p[:, 0])) + 180.0) / 3.0
    t_row = (np.degrees(np.arctan2(p[:, 2], np.hypot(p[:, 0], p[:, 1]))) + 10.0) / 5.0
    clear = (np.abs(t_col - np.round(t_col)) > 1e-6) & (np.abs(t_row - np.round(t_row)) > 1e-6)
    keep = clear & (t_row >= 0) & (t_row < 6) & (r < 10.0)
    near = np.full((6, 120), 10.0)
    np.minimum.at(near, (np.floor(t_row[keep]).astype(int), np.floor(t_col[keep]).astype(int) % 120), r[keep])
    out = encode(pts[clear], None, None)
    np.testing.assert_allclose(out[0], 10.0 - near, rtol=0, atol=1e-6)
    assert (out[0] > 0).sum() > 600


def test_lidar_ranges_at_and_beyond_r_max_dropped():
    lidar = np.array(
        [
            [10.0, 0.0, 0.0],  # exactly r_max
            [6.0, 8.0, 0.0],  # range exactly 10, cell (2, 77)
            [12.0, 0.0, 0.0],
            [0.0, -9.999, 0.0],  # kept: 10 - 9.999 in cell (2, 30)
            [0.0, 0.0, 0.0],  # zero range
        ]
    )
    out = encode(lidar, None, None)
    got = nonzero_cells(out[0])
    assert set(got) == {(2, 30)}
    assert got[(2, 30)] == pytest.approx(0.001, rel=1e-4)
    cfg = PSTOConfig(r_max=13.0)
    got = nonzero_cells(encode(lidar, None, None, cfg)[0])
    assert got[(2, 60)] == pytest.approx(3.0)  # 13 - min(10, 12)
    assert got[(2, 77)] == pytest.approx(3.0)


def test_lidar_outside_fov_dropped():
    lidar = np.array([[1.0, 0.0, 1.0], [1.0, 0.0, -0.5], direction(10.0, 20.0, 2.0), [0.0, 0.0, 3.0]])
    assert not encode(lidar, None, None).any()


def test_nan_and_inf_rows_dropped_not_propagated():
    good = np.array([[2.0, 0.0, 0.0], [0.0, 4.0, 0.0]])
    bad = np.array([[np.nan, 0.0, 0.0], [np.inf, 0.0, 0.0], [1.0, -np.inf, 0.0], [1.0, 0.0, np.nan]])
    out = encode(np.concatenate([bad[:2], good[:1], bad[2:], good[1:]]), None, None)
    assert np.isfinite(out).all()
    got = nonzero_cells(out[0])
    assert got == {(2, 60): pytest.approx(8.0), (2, 90): pytest.approx(6.0)}
    evader = np.array([[np.nan, 0.0, 0.0], [2.0, 0.0, 0.0]])  # k = 1 only: 2 / 2 * 0.9
    team = np.array([[[0.0, np.inf, 0.0], [0.0, 0.5, 0.0]]])  # k = 1 only: -1 / 0.5 * 0.9
    got = nonzero_cells(encode(np.zeros((0, 3)), evader, team)[1])
    assert got == {(2, 60): pytest.approx(0.9), (2, 90): pytest.approx(-1.8)}


def test_float32_and_float64_inputs_agree():
    rng = np.random.default_rng(3)
    pts = rng.uniform(-8, 8, size=(5000, 3)).astype(np.float32)
    a = encode(pts, pts[:11], pts[None, 11:22], CFG)
    b = encode(pts.astype(np.float64), pts[:11].astype(np.float64), pts[None, 11:22].astype(np.float64))
    np.testing.assert_array_equal(a, b)
    assert a[0].any() and a[1].any()


# ---------------------------------------------------------------------------------------------
# Channel 1: intent (eqs. 6-11)


def test_evader_decay_and_max_aggregation():
    evader = np.array(
        [
            [2.0, 0.0, 0.0],  # k=0, cell (2, 60): 2 / 2 * 1 = 1.0
            [1.5, 0.0, 0.0],  # k=1, cell (2, 60): 2 / 1.5 * 0.9 = 1.2 -> max 1.2
            [0.0, 3.0, 0.0],  # k=2, cell (2, 90): 2 / 3 * 0.81 = 0.54
            [0.0, 3.5, 0.0],  # k=3, cell (2, 90): 2 / 3.5 * 0.729 = 0.41657 -> max 0.54
        ]
    )
    got = nonzero_cells(encode(np.zeros((0, 3)), evader, None)[1])
    assert got == {(2, 60): pytest.approx(1.2, rel=1e-6), (2, 90): pytest.approx(0.54, rel=1e-6)}


def test_evader_temporal_decay_custom_strength():
    cfg = PSTOConfig(v_evader=4.0, lambda_evader=0.5)
    # Unit range, at the centres of columns 60, 70, 80, 90: psi = 4 * 0.5^k.
    evader = np.array([direction(1.5 + 30.0 * k, 2.5) for k in range(4)])
    out = encode(np.zeros((0, 3)), evader, None, cfg)
    assert nonzero_cells(out[1]) == {
        (2, 60): pytest.approx(4.0),
        (2, 70): pytest.approx(2.0),
        (2, 80): pytest.approx(1.0),
        (2, 90): pytest.approx(0.5),
    }
    assert not out[0].any()


def test_evader_limited_by_fov_not_by_r_max():
    evader = np.array([[50.0, 0.0, 0.0], [0.0, 0.0, 5.0], [1.0, 0.0, 1.0]])  # 50 m, straight up, 45°
    got = nonzero_cells(encode(np.zeros((0, 3)), evader, None)[1])
    assert got == {(2, 60): pytest.approx(2.0 / 50.0)}


def test_teammate_min_aggregation_and_sum_with_evader():
    evader = np.array(
        [
            [4.0, 0.0, 0.0],  # k=0, cell (2, 60): 2 / 4 = 0.5
            [0.0, -2.0, 0.0],  # k=1, cell (2, 30): 2 / 2 * 0.9 = 0.9
        ]
    )
    team = np.array(
        [
            [[1.0, 0.0, 0.0], [-2.0, 0.0, 0.0]],  # m=0: k=0 (2, 60): -1; k=1 (2, 0): -1/2 * 0.9 = -0.45
            [[-4.0, 0.0, 0.0], [-1.0, 0.0, 0.0]],  # m=1: k=0 (2, 0): -0.25; k=1 (2, 0): -0.9
        ]
    )
    got = nonzero_cells(encode(np.zeros((0, 3)), evader, team)[1])
    assert got == {
        (2, 60): pytest.approx(0.5 - 1.0),  # evader and teammate share the cell: sum
        (2, 30): pytest.approx(0.9),
        (2, 0): pytest.approx(-0.9),  # min of -0.45, -0.25, -0.9
    }


def test_teammate_custom_strength_and_decay():
    cfg = PSTOConfig(v_teammate=3.0, lambda_teammate=0.5)
    team = np.array([[direction(-88.5, 12.5, 2.0), direction(91.5, -7.5, 0.5), [np.nan] * 3]])
    got = nonzero_cells(encode(np.zeros((0, 3)), None, team, cfg)[1])
    # -3 / 2 * 1 in (4, 30); -3 / 0.5 * 0.5 in (0, 90).
    assert got == {(4, 30): pytest.approx(-1.5), (0, 90): pytest.approx(-3.0)}


def test_empty_inputs_give_zeros():
    for out in (
        encode(np.zeros((0, 3)), None, None),
        encode(np.zeros((0, 3), np.float32), np.zeros((0, 3)), np.zeros((0, 11, 3))),
        encode(np.empty((0, 3)), None, np.zeros((0, 0, 3))),
    ):
        assert out.shape == (2, 6, 120) and out.dtype == np.float32
        assert not out.any()


# ---------------------------------------------------------------------------------------------
# Shapes and errors


@pytest.mark.parametrize(
    ("args", "message"),
    [
        ((np.zeros((5, 2)), None, None), "lidar_points must have shape (N, 3), got (5, 2)"),
        ((np.zeros((2, 5, 3)), None, None), "lidar_points must have shape (N, 3), got (2, 5, 3)"),
        ((np.zeros((5, 3)), np.zeros(11), None), "evader_points must have shape (K+1, 3), got (11,)"),
        ((np.zeros((5, 3)), np.zeros((11, 4)), None), "evader_points must have shape (K+1, 3), got (11, 4)"),
        (
            (np.zeros((5, 3)), None, np.zeros((11, 3))),
            "teammate_points must have shape (M, K+1, 3), got (11, 3)",
        ),
    ],
)
def test_encode_shape_errors(args, message):
    with pytest.raises(ValueError) as err:
        encode(*args)
    assert str(err.value) == message


def test_encode_batch_shape_errors():
    with pytest.raises(ValueError, match=r"lidar_points must have shape \(B, N, 3\).*got \(4, 3\)"):
        encode_batch(np.zeros((4, 3)), None, None)
    with pytest.raises(ValueError, match=r"lidar_points\[1\] must have shape \(Ni, 3\), got \(2, 2\)"):
        encode_batch([np.zeros((3, 3)), np.zeros((2, 2))], None, None)
    with pytest.raises(
        ValueError, match=r"evader_points must have shape \(B, K\+1, 3\) with B=2, got \(3, 11, 3\)"
    ):
        encode_batch(np.zeros((2, 5, 3)), np.zeros((3, 11, 3)), None)
    with pytest.raises(ValueError, match=r"teammate_points .* with B=2, got \(2, 11, 3\)"):
        encode_batch(np.zeros((2, 5, 3)), None, np.zeros((2, 11, 3)))


# ---------------------------------------------------------------------------------------------
# Batch == per agent


def _random_agents(rng: np.random.Generator, b: int, n_max: int, m_max: int, k1: int):
    agents = []
    for i in range(b):
        n = int(rng.integers(0, n_max + 1))
        r = rng.uniform(0.0, 12.0, n)
        az = rng.uniform(-np.pi, np.pi, n)
        el = np.radians(rng.uniform(-15.0, 25.0, n))
        lidar = np.stack([r * np.cos(el) * np.cos(az), r * np.cos(el) * np.sin(az), r * np.sin(el)], 1)
        lidar[rng.random(n) < 0.02] = np.nan
        lidar = lidar.astype(np.float32 if i % 2 else np.float64)
        evader = None if i % 3 == 0 else rng.uniform(-6, 6, (k1, 3))
        m = int(rng.integers(0, m_max + 1))
        team = extrapolate_constant_velocity(
            rng.uniform(-5, 5, (m, 3)), rng.uniform(-2, 2, (m, 3)), k1 - 1, 0.1
        )
        agents.append((lidar, evader, team))
    return agents


def test_encode_batch_bitwise_equal_to_encode():
    rng = np.random.default_rng(11)
    b, n_max, m_max, k1 = 7, 3000, 3, CFG.horizon + 1
    agents = _random_agents(rng, b, n_max, m_max, k1)
    lidar_pad = np.full((b, n_max, 3), np.nan)
    evader_pad = np.full((b, k1, 3), np.nan)
    team_pad = np.full((b, m_max, k1, 3), np.nan)
    for i, (lidar, evader, team) in enumerate(agents):
        lidar_pad[i, : len(lidar)] = lidar
        if evader is not None:
            evader_pad[i] = evader
        team_pad[i, : len(team)] = team
    expected = np.stack([encode(*agent) for agent in agents])
    assert expected[:, 0].any() and (expected[:, 1] > 0).any() and (expected[:, 1] < 0).any()

    padded = encode_batch(lidar_pad, evader_pad, team_pad, CFG)
    listed = encode_batch([a[0] for a in agents], evader_pad, team_pad, CFG)
    assert padded.shape == (b, 2, 6, 120) and padded.dtype == np.float32
    np.testing.assert_array_equal(padded.view(np.uint32), expected.view(np.uint32))
    np.testing.assert_array_equal(listed.view(np.uint32), expected.view(np.uint32))


def test_encode_batch_none_intents_and_empty_batch():
    lidar = np.array([[[2.0, 0.0, 0.0]], [[np.nan, np.nan, np.nan]]])
    out = encode_batch(lidar, None, None)
    assert out.shape == (2, 2, 6, 120)
    assert nonzero_cells(out[0, 0]) == {(2, 60): pytest.approx(8.0)}
    assert not out[1].any() and not out[:, 1].any()
    assert encode_batch([], None, None).shape == (0, 2, 6, 120)


# ---------------------------------------------------------------------------------------------
# Teammate prediction (eq. 9)


def test_extrapolate_constant_velocity_hand_values():
    traj = extrapolate_constant_velocity(np.array([1.0, 2.0, 3.0]), np.array([0.5, -1.0, 0.0]), 3, 0.1)
    np.testing.assert_allclose(
        traj, [[1.0, 2.0, 3.0], [1.05, 1.9, 3.0], [1.1, 1.8, 3.0], [1.15, 1.7, 3.0]], rtol=0, atol=1e-12
    )


def test_extrapolate_constant_velocity_broadcasts():
    pos = np.array([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]])
    traj = extrapolate_constant_velocity(pos, [2.0, 0.0, -1.0], 2, 0.5)
    assert traj.shape == (2, 3, 3)
    np.testing.assert_allclose(traj[1], [[1.0, 1.0, 1.0], [2.0, 1.0, 0.5], [3.0, 1.0, 0.0]])
    only_now = extrapolate_constant_velocity(pos, np.ones((2, 3)), 0, 0.1)
    np.testing.assert_array_equal(only_now, pos[:, None, :])


def test_extrapolate_constant_velocity_errors():
    with pytest.raises(ValueError, match=r"vel must have shape \(\.\.\., 3\), got \(2,\)"):
        extrapolate_constant_velocity(np.zeros(3), np.zeros(2), 3, 0.1)
    with pytest.raises(ValueError, match="horizon must be an integer >= 0, got -1"):
        extrapolate_constant_velocity(np.zeros(3), np.zeros(3), -1, 0.1)
    with pytest.raises(ValueError, match="dt must be a finite number > 0, got 0.0"):
        extrapolate_constant_velocity(np.zeros(3), np.zeros(3), 3, 0.0)


def test_encoding_on_threads_is_bitwise_the_serial_encoding():
    rng = np.random.default_rng(7)
    clouds = [
        rng.normal(0, 4, (n, 3)).astype(dtype)
        for n, dtype in [(5000, np.float32), (0, np.float32), (3000, np.float64)]
    ]
    clouds[0][::97] = np.nan  # dropped rows change nothing
    evader = rng.normal(0, 3, (3, 11, 3))
    evader[1] = np.nan  # an agent without an evader estimate
    team = rng.normal(0, 3, (3, 2, 11, 3))
    serial = encode_batch(clouds, evader, team, threads=1)
    for threads in (2, 3, 8):
        np.testing.assert_array_equal(encode_batch(clouds, evader, team, threads=threads), serial)
    for i, c in enumerate(clouds):  # and each agent's grid is its own encode()
        np.testing.assert_array_equal(serial[i], encode(c, evader[i], team[i]))
