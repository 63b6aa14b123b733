"""The left-right reflection (world y -> -y) of a pursuer's observation, checked against the
encoder and the proprioception kernel fed the reflected world."""

from __future__ import annotations

import numpy as np
import pytest

from psto_mj.geometry import quat_to_mat, rpy_quat
from psto_mj.perception.pipeline import proprio_vector
from psto_mj.perception.psto import PSTOConfig, encode
from psto_mj.perception.reflection import mirror_columns, reflect_commands, reflect_proprio, reflect_psto

M = np.diag([1.0, -1.0, 1.0])


def _scene(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """LiDAR points, an evader track (K+1, 3) and two teammate tracks (2, K+1, 3), body frame."""
    lidar = np.column_stack([rng.uniform(-9, 9, (500, 2)), rng.uniform(-0.5, 1.5, 500)])
    start = rng.uniform(-6, 6, (3, 2))
    step = rng.uniform(-0.2, 0.2, (3, 2))
    k = np.arange(11)[:, None]
    tracks = np.stack([np.column_stack([s + k * d, np.zeros(11)]) for s, d in zip(start, step, strict=True)])
    return lidar, tracks[0], tracks[1:]


def test_the_default_grid_reflects_column_h_to_119_minus_h():
    assert np.array_equal(mirror_columns(PSTOConfig()), np.arange(119, -1, -1))


@pytest.mark.parametrize("azim_min_deg", [-180.0, -90.0, -1.5, 45.0])
def test_the_encoding_of_the_reflected_world_is_the_reflected_encoding(azim_min_deg):
    cfg = PSTOConfig(azim_min_deg=azim_min_deg)
    rng = np.random.default_rng(7)
    for _ in range(5):
        lidar, evader, mates = _scene(rng)
        grid = encode(lidar, evader, mates, cfg)
        mirrored = encode(lidar @ M, evader @ M, mates @ M, cfg)
        assert np.count_nonzero(grid[0]) > 100 and np.count_nonzero(grid[1]) > 2
        np.testing.assert_array_equal(reflect_psto(grid, cfg), mirrored)
        np.testing.assert_array_equal(reflect_psto(reflect_psto(grid, cfg), cfg), grid)  # an involution


def test_a_grid_whose_columns_are_not_symmetric_is_refused():
    with pytest.raises(ValueError, match="no left-right reflection.*multiple of half a column"):
        mirror_columns(PSTOConfig(azim_min_deg=-179.0))


def test_proprioception_of_the_reflected_drone_is_the_reflected_proprioception():
    rng = np.random.default_rng(3)
    for _ in range(20):
        roll, pitch, yaw = rng.uniform(-0.4, 0.4), rng.uniform(-0.4, 0.4), rng.uniform(-np.pi, np.pi)
        vel, omega, prev = rng.normal(size=3), rng.normal(size=3), rng.normal(size=2)
        here = proprio_vector(rpy_quat(roll, pitch, yaw)[None], vel[None], omega[None], prev[None])[0]
        # The reflected drone: roll and yaw change sign, pitch does not; world velocity M v; body
        # rates, a pseudovector, -M omega; the previous command's lateral part changes sign.
        q = rpy_quat(-roll, pitch, -yaw)
        there = proprio_vector(q[None], (M @ vel)[None], (-M @ omega)[None], (prev * [1, -1])[None])[0]
        np.testing.assert_allclose(reflect_proprio(here), there, atol=1e-6)
        # The attitude of the reflection is M R M.
        R = quat_to_mat(here[:4].astype(np.float64))
        np.testing.assert_allclose(
            quat_to_mat(reflect_proprio(here)[:4].astype(np.float64)), M @ R @ M, atol=1e-6
        )


def test_commands_reflect_their_lateral_part_and_shapes_are_checked():
    np.testing.assert_array_equal(
        reflect_commands(np.array([[0.5, 0.3], [-0.2, -0.7]])), [[0.5, -0.3], [-0.2, 0.7]]
    )
    with pytest.raises(ValueError, match="2 entries"):
        reflect_commands(np.zeros((2, 3)))
    with pytest.raises(ValueError, match="12 entries"):
        reflect_proprio(np.zeros((2, 11)))
