"""Rangefinder-array LiDAR: ray patterns, per-episode noise, and the MuJoCo ray caster.

Each pursuer casts a pattern of rays from its ``lidar`` site once per LiDAR frame (the policy
rate, not every physics substep) with ``mujoco.mj_multiRay`` against obstacles and drones (its
own body excluded), while the boundary wall and the floor are intersected analytically
(:mod:`psto_mj.perception.boundary`, identical geometry, a fraction of the cost). The output is what a
driver publishes: an (N, 3) float32 point cloud in the sensor frame (the body axes, origin at
the LiDAR), without the rays that returned nothing.

The PSTO is egocentric from the sensor, so the encoder's "body frame" is this frame: body
axes, origin at the ``lidar`` site 9 cm above the centre of mass. That also keeps teammates
and the evader, which fly at the same altitude as the pursuer's centre of mass, at -1 to -5
degrees of elevation (PSTO row 1) instead of exactly on the 0-degree edge between rows 1 and 2,
where millimetres of altitude jitter would flip them from row to row.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numba
import numpy as np

from psto_mj.models.constants import airframe
from psto_mj.perception.boundary import cast_boundary
from psto_mj.validation import check_choice, check_int, check_interval, check_positive, check_real

PATTERNS = ("grid", "livox")
# Which geom groups rays see: obstacles (0) and drone collision primitives (3). The floor (1)
# and the wall (4) are cast analytically; visual geoms (2) would double the drones.
RAY_GEOMGROUP = np.array([1, 0, 0, 1, 0, 0], dtype=np.uint8)
LIDAR_OFFSET = np.array(airframe().lidar_offset)
"""The ``lidar`` site in the body frame (read from quadrotor.xml), m: the origin of the PSTO frame."""


@dataclass(frozen=True)
class LidarConfig:
    """LiDAR geometry, pattern and noise."""

    enabled: bool = True
    """Off: no rays are cast and the LiDAR channel of the PSTO is zero."""
    pattern: str = "grid"
    """``grid``: a regular azimuth x elevation grid; ``livox``: a Mid-360-like non-repetitive
    pattern that moves every frame."""
    azimuth_rays: int = 120
    """Grid columns over 360 deg (one per PSTO column at the default)."""
    elevation_rays: int = 6
    """Grid rows over [elev_min, elev_max] (one per PSTO row at the default)."""
    livox_rays: int = 720
    """Rays per frame of the ``livox`` pattern."""
    elev_min_deg: float = -10.0
    elev_max_deg: float = 20.0
    r_max: float = 10.0
    """Maximum range, m; rays without a return within it give no point."""
    noise: bool = True
    """Randomised noise per episode (uniform in the ranges below); off gives exact ranges."""
    range_std: tuple[float, float] = (0.01, 0.03)
    """Gaussian range noise std, m (the Mid-360 datasheet gives 2 cm at 10 m, 1 sigma)."""
    range_bias: tuple[float, float] = (-0.02, 0.02)
    """Additive range bias, m."""
    range_scale: tuple[float, float] = (0.995, 1.005)
    """Multiplicative range scale."""
    dropout: tuple[float, float] = (0.0, 0.05)
    """Per-ray probability of no return."""
    spurious: tuple[float, float] = (0.0, 0.003)
    """Per-ray probability of a spurious return at a uniform random range."""

    def __post_init__(self) -> None:
        o = "LidarConfig"
        check_choice(o, "pattern", self.pattern, PATTERNS)
        for name in ("azimuth_rays", "elevation_rays", "livox_rays"):
            check_int(o, name, getattr(self, name), 1, 100_000)
        check_real(o, "elev_min_deg", self.elev_min_deg, -90.0, 90.0, hi_open=True)
        check_real(o, "elev_max_deg", self.elev_max_deg, self.elev_min_deg, 90.0, lo_open=True)
        check_positive(o, ("r_max", self.r_max))
        for name, lo, hi in (
            ("range_std", 0.0, 1.0),
            ("range_bias", -1.0, 1.0),
            ("range_scale", 0.5, 1.5),
            ("dropout", 0.0, 1.0),
            ("spurious", 0.0, 1.0),
        ):
            check_interval(o, name, getattr(self, name), lo, hi)

    @property
    def num_rays(self) -> int:
        return self.azimuth_rays * self.elevation_rays if self.pattern == "grid" else self.livox_rays


def lidar_origins(pos: np.ndarray, rot: np.ndarray) -> np.ndarray:
    """World positions (..., 3) of the LiDARs of drones at ``pos`` (..., 3) with body-to-world
    rotations ``rot`` (..., 3, 3): the origin of each drone's PSTO frame."""
    return pos + rot @ LIDAR_OFFSET


def sensor_origin(data: mujoco.MjData, body: int) -> np.ndarray:
    """World position of the LiDAR of the drone whose body id is ``body`` (needs kinematics)."""
    return lidar_origins(data.xpos[body], data.xmat[body].reshape(3, 3))


def grid_pattern(cfg: LidarConfig) -> np.ndarray:
    """Unit ray directions (R, 3) in the sensor frame at the centres of a regular grid.

    Rows are elevations (lowest first), columns azimuths from -180 deg, so with the defaults
    each ray falls in the centre of one PSTO cell.
    """
    d_az = 2 * np.pi / cfg.azimuth_rays
    az = -np.pi + d_az * (np.arange(cfg.azimuth_rays) + 0.5)
    lo, hi = np.deg2rad(cfg.elev_min_deg), np.deg2rad(cfg.elev_max_deg)
    el = lo + (hi - lo) * (np.arange(cfg.elevation_rays) + 0.5) / cfg.elevation_rays
    el_g, az_g = np.meshgrid(el, az, indexing="ij")
    return _spherical(az_g.ravel(), el_g.ravel())


def livox_pattern(cfg: LidarConfig, frame: int) -> np.ndarray:
    """Unit ray directions (R, 3) of frame ``frame`` of a Mid-360-like non-repetitive scan.

    Azimuth advances by the golden angle per ray and elevation follows a rosette-like
    low-discrepancy sequence, both shifted every frame, so the pattern never repeats and
    accumulated frames cover the field of view uniformly (as the Mid-360's does). Only the
    [elev_min, elev_max] band is simulated: the encoder drops everything else.
    """
    k = np.arange(cfg.livox_rays, dtype=np.float64) + frame * cfg.livox_rays
    golden = (np.sqrt(5.0) - 1.0) / 2.0
    az = -np.pi + 2 * np.pi * np.mod(k * golden, 1.0)
    u = np.mod(k * np.sqrt(2.0) / 2.0 + 0.5 * np.sin(k * golden * 0.01), 1.0)
    lo, hi = np.deg2rad(cfg.elev_min_deg), np.deg2rad(cfg.elev_max_deg)
    return _spherical(az, lo + (hi - lo) * u)


def _spherical(az: np.ndarray, el: np.ndarray) -> np.ndarray:
    c = np.cos(el)
    return np.stack([c * np.cos(az), c * np.sin(az), np.sin(el)], axis=-1)


@dataclass
class LidarNoise:
    """One episode's noise parameters for one sensor."""

    std: float = 0.0
    bias: float = 0.0
    scale: float = 1.0
    dropout: float = 0.0
    spurious: float = 0.0

    @classmethod
    def sample(cls, cfg: LidarConfig, rng: np.random.Generator) -> LidarNoise:
        if not cfg.noise:
            return cls()
        return cls(
            *(
                float(rng.uniform(*getattr(cfg, n)))
                for n in ("range_std", "range_bias", "range_scale", "dropout", "spurious")
            )
        )

    def apply(self, ranges: np.ndarray, r_max: float, rng: np.random.Generator) -> np.ndarray:
        """Noisy copy of ``ranges`` (inf = no return); dropped rays become inf."""
        if self.std == 0 and self.bias == 0 and self.scale == 1 and self.dropout == 0 and self.spurious == 0:
            return ranges
        # The draws stay numpy's, in this order (same seed, same noise); only the arithmetic is
        # compiled. Empty arrays stand for the draws a zero probability does not make.
        gauss = rng.normal(0.0, self.std, ranges.shape)
        drop = rng.random(ranges.shape) if self.dropout > 0 else _NO_DRAWS
        spur = rng.random(ranges.shape) if self.spurious > 0 else _NO_DRAWS
        values = rng.uniform(0.1, r_max, np.count_nonzero(spur < self.spurious)) if spur.size else _NO_DRAWS
        out = np.empty_like(ranges, dtype=np.float64)
        _noisy_ranges(
            ranges, self.scale, self.bias, gauss, drop, self.dropout, spur, self.spurious, values, out
        )
        return out


_NO_DRAWS = np.empty(0)


@numba.njit(cache=True)
def _noisy_ranges(ranges, scale, bias, gauss, drop, dropout, spur, spurious, values, out) -> None:
    """:meth:`LidarNoise.apply` on given draws: ``ranges * scale + bias + gauss`` (at least
    1 mm) where there is a return, inf where ``drop < dropout``, the next of ``values`` where
    ``spur < spurious`` (the empty draws of a zero probability change nothing)."""
    j = 0
    for i in range(ranges.shape[0]):
        r = ranges[i]
        v = np.inf
        if np.isfinite(r):
            v = max(r * scale + bias + gauss[i], 1e-3)
        if drop.shape[0] and drop[i] < dropout:
            v = np.inf
        if spur.shape[0] and spur[i] < spurious:
            v = values[j]
            j += 1
        out[i] = v


@numba.njit(cache=True)
def _first_returns(geomid, dist, boundary, out) -> None:
    """Range per ray: MuJoCo's hit (geom id >= 0) or the analytic boundary, whichever is nearer."""
    for i in range(geomid.shape[0]):
        out[i] = min(dist[i] if geomid[i] >= 0 else np.inf, boundary[i])


@numba.njit(cache=True)
def _cloud(dirs, ranges, r_max):
    """Sensor-frame points (float32) of the rays that returned within ``r_max``, and the nearest."""
    hit = ranges < r_max
    m = np.count_nonzero(hit)
    cloud = np.empty((m, 3), np.float32)
    nearest = np.inf
    j = 0
    for i in range(ranges.shape[0]):
        if hit[i]:
            r = ranges[i]
            nearest = min(nearest, r)
            for a in range(3):
                cloud[j, a] = np.float32(dirs[i, a] * r)
            j += 1
    return cloud, nearest


class Lidar:
    """The LiDARs of a team of drones in one MuJoCo world.

    Args:
        cfg: sensor configuration.
        body_ids: MuJoCo body id of each drone (its own body is excluded from its rays).
        arena_radius, wall_segments, wall_height: boundary geometry for the analytic cast.
    """

    def __init__(
        self,
        cfg: LidarConfig,
        body_ids: np.ndarray,
        arena_radius: float,
        wall_segments: int,
        wall_height: float,
    ) -> None:
        self.cfg = cfg
        self.body_ids = np.asarray(body_ids, dtype=np.int64)
        self.arena = (float(arena_radius), int(wall_segments), float(wall_height))
        self.frame = 0
        self._grid = grid_pattern(cfg) if cfg.pattern == "grid" else None
        n = cfg.num_rays
        self._geomid = np.zeros(n, dtype=np.int32)
        self._dist = np.zeros(n, dtype=np.float64)
        self._ranges = np.zeros(n, dtype=np.float64)
        self.noise = [LidarNoise() for _ in self.body_ids]

    def reset(self, rng: np.random.Generator) -> None:
        """New episode: resample each sensor's noise and restart the scan pattern."""
        self.frame = 0
        self.noise = [LidarNoise.sample(self.cfg, rng) for _ in self.body_ids]

    def origins(self, data: mujoco.MjData) -> list[np.ndarray]:
        """Each drone's LiDAR world position (:func:`sensor_origin`; needs kinematics)."""
        return [sensor_origin(data, body) for body in self.body_ids]

    def directions(self) -> np.ndarray:
        """Sensor-frame ray directions of the current frame."""
        return self._grid if self._grid is not None else livox_pattern(self.cfg, self.frame)

    def scan(
        self,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        rng: np.random.Generator,
        origins: list[np.ndarray] | None = None,
    ) -> tuple[list[np.ndarray], np.ndarray]:
        """One frame for every drone: sensor-frame clouds (list of (Ni, 3) float32) and each
        drone's minimum measured range (inf when it saw nothing). ``origins``: each sensor's
        world position if the caller has it (:meth:`origins`)."""
        dirs = self.directions()
        r_max = self.cfg.r_max
        origins = self.origins(data) if origins is None else origins
        clouds, min_range = [], np.full(len(self.body_ids), np.inf)
        for i, body in enumerate(self.body_ids):
            rot = data.xmat[body].reshape(3, 3)
            origin = origins[i]
            world_dirs = dirs @ rot.T
            mujoco.mj_multiRay(
                model,
                data,
                origin,
                world_dirs.ravel(),
                RAY_GEOMGROUP,
                1,
                int(body),
                self._geomid,
                self._dist,
                None,
                len(dirs),
                r_max,
            )
            boundary = cast_boundary(origin, world_dirs, *self.arena)
            _first_returns(self._geomid, self._dist, boundary, self._ranges)
            ranges = self.noise[i].apply(self._ranges, r_max, rng)
            cloud, min_range[i] = _cloud(dirs, ranges, r_max)
            clouds.append(cloud)
        self.frame += 1
        return clouds, min_range
