"""Predictive Spatio-Temporal Observation (PSTO) encoder (paper Section III-B; docs/conventions.md).

Pure numpy + numba, no MuJoCo: simulation, log replay and deployment run this same code.

A body-frame point p = (x, y, z) projects (Π, eq. 1) to row v (elevation) and column h (azimuth):
φ = atan2(y, x) in [−180°, 180°), θ = atan2(z, √(x² + y²)), h = ⌊(φ − φ_min)/Δφ⌋,
v = ⌊(θ − θ_min)/Δθ⌋. Row 0 is the lowest elevation, column 0 starts at φ_min (−180° by
default, where φ = +180° wraps back to column 0). Points with θ outside [θ_min, θ_max), zero range
or a NaN/inf coordinate are dropped. The output has two channels:

0. LiDAR proximity (eq. 2): r_max − min‖p‖ over the cell's points with ‖p‖ < r_max, 0 if empty.
1. Intent (eqs. 6-11): max over the cell of V_e/‖p_k‖·λ_e^k for the evader prediction plus
   min over the cell of −V_t/‖p_k‖·λ_t^k for the teammates' predictions, each 0 where it has
   no point. Intent points are limited by the field of view only, not by r_max.

Implementation note: two atan2 calls per point cost ~40 ns on this machine, more than the whole
0.5 ms budget for a 20,000-point frame. Each angle is instead estimated with a polynomial (error
< 1.2e-5 rad) in a branch-free loop that LLVM vectorises; only a point whose estimate lies within
the error bound of a bin edge (~0.2 % of them) is then placed by an exact orientation test (the
sign of a 2-D cross product) against that edge. The result is the floor formula's bin without
atan2's round-off: every edge is moved down by ``_EDGE_TOL`` of a bin, so a point computed on an
edge (say elevation 20° built from sin/cos) lands in the upper bin.

This module is longer than most (about 430 lines) on purpose: the config's edge tables, the
numba kernels that read them by position and the shape-checking front ends change together,
and keeping them in one file keeps the tables' layout private.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from functools import cached_property
from numbers import Integral, Real

import numpy as np
from numba import njit

from psto_mj.validation import check_int, check_positive, check_real, fail

__all__ = [
    "DEFAULT_CONFIG",
    "PSTOConfig",
    "encode",
    "encode_batch",
    "extrapolate_constant_velocity",
    "project",
]

# Bin edges move down by this fraction of a bin, so that points a few ulps below an edge (the
# round-off of constructing a point "on" it) count as on it, i.e. in the upper bin.
_EDGE_TOL = 1e-9
# Bound on the error of _atan2_estimate (1.15e-5 rad measured), with a margin: points whose
# estimate lies this close to a bin edge get the exact edge test.
_EST_ERR_RAD = 4e-5
# That test only looks at the nearest edge, so the error must stay well inside half a bin:
# 4e-5 rad is 23 % of a bin of this width.
_MIN_BIN_DEG = 0.01


@dataclass(frozen=True)
class PSTOConfig:
    """Grid geometry and intent constants of the PSTO encoder.

    rows, cols: elevation and azimuth bins (6 x 120: 5° x 3° cells; the paper's "120 x 6").
    elev_min_deg, elev_max_deg: vertical field of view [θ_min, θ_max) in degrees, within (−90, 90).
    azim_min_deg: azimuth where column 0 starts; the columns always cover 360°.
    r_max: LiDAR range (m); channel 0 is r_max − min range.
    v_evader, lambda_evader: evader strength V_evader and temporal decay λ_e (eq. 6).
    v_teammate, lambda_teammate: teammate strength V_teammate and decay λ_t (eq. 10).
    horizon: prediction steps T_future; a trajectory has horizon + 1 points (k = 0 is "now").
    step_dt: prediction step Δt of eq. (9) in seconds, the policy period.
    """

    rows: int = 6
    cols: int = 120
    elev_min_deg: float = -10.0
    elev_max_deg: float = 20.0
    azim_min_deg: float = -180.0
    r_max: float = 10.0
    v_evader: float = 2.0
    lambda_evader: float = 0.9
    v_teammate: float = 1.0
    lambda_teammate: float = 0.9
    horizon: int = 10
    step_dt: float = 0.1

    def __post_init__(self) -> None:
        o, inf = "PSTOConfig", math.inf
        check_int(o, "rows", self.rows, 1)
        check_int(o, "cols", self.cols, 1)
        check_real(o, "elev_min_deg", self.elev_min_deg, -90.0, 90.0, True, True)
        check_real(o, "elev_max_deg", self.elev_max_deg, self.elev_min_deg, 90.0, True, True)
        check_real(o, "azim_min_deg", self.azim_min_deg)
        check_positive(o, ("r_max", self.r_max), ("v_evader", self.v_evader), ("v_teammate", self.v_teammate))
        check_real(o, "lambda_evader", self.lambda_evader, 0.0, 1.0, lo_open=True)
        check_real(o, "lambda_teammate", self.lambda_teammate, 0.0, 1.0, lo_open=True)
        check_int(o, "horizon", self.horizon, 0)
        check_real(o, "step_dt", self.step_dt, 0.0, inf, lo_open=True)
        max_cols = round(360.0 / _MIN_BIN_DEG)
        if self.cols > max_cols:
            fail(o, "cols", f"<= {max_cols} (azimuth bins of at least {_MIN_BIN_DEG}°)", self.cols)
        max_rows = math.floor((self.elev_max_deg - self.elev_min_deg) / _MIN_BIN_DEG + 1e-9)
        if self.rows > max_rows:
            fail(o, "rows", f"<= {max_rows} (elevation bins of at least {_MIN_BIN_DEG}°)", self.rows)

    @property
    def d_azim_deg(self) -> float:
        """Azimuth bin width Δφ in degrees."""
        return 360.0 / self.cols

    @property
    def d_elev_deg(self) -> float:
        """Elevation bin width Δθ in degrees."""
        return (self.elev_max_deg - self.elev_min_deg) / self.rows

    @property
    def shape(self) -> tuple[int, int, int]:
        """Shape of one encoded observation: (2, rows, cols)."""
        return (2, self.rows, self.cols)

    @cached_property
    def azim_centers_rad(self) -> np.ndarray:
        """Azimuth of each column's centre (cols,), radians, wrapped into [−π, π); read-only."""
        deg = self.azim_min_deg + (np.arange(self.cols) + 0.5) * self.d_azim_deg
        out = np.radians((deg + 180.0) % 360.0 - 180.0)
        out.flags.writeable = False
        return out

    @cached_property
    def elev_centers_rad(self) -> np.ndarray:
        """Elevation of each row's centre (rows,), radians, row 0 lowest; read-only."""
        out = np.radians(self.elev_min_deg + (np.arange(self.rows) + 0.5) * self.d_elev_deg)
        out.flags.writeable = False
        return out

    @cached_property
    def _geometry(self) -> tuple:
        """Constants of the numba projection, see ``_estimate`` and ``_snap_bins``."""
        d_az = math.radians(self.d_azim_deg)
        d_el = math.radians(self.d_elev_deg)
        # Azimuth origin moved by whole turns into (-3π, -π], so φ - origin >= 0 for every φ in
        # [-π, π]: column estimates then lie in [0, 2 cols], the edge table covers them.
        az_off = math.radians(self.azim_min_deg)
        az_off -= 2.0 * math.pi * math.ceil((az_off + math.pi) / (2.0 * math.pi))
        az_edges = az_off + (np.arange(2 * self.cols + 1) - _EDGE_TOL) * d_az
        col_of = np.arange(-1, 2 * self.cols + 1) % self.cols  # column of edge index - 1 .. 2 cols
        # Padded row edges: index e is edge e - 1; the two ends are never looked up.
        el_edges = math.radians(self.elev_min_deg) + (np.arange(-1, self.rows + 2) - _EDGE_TOL) * d_el
        scalars = (
            az_off,
            1.0 / d_az,
            2.0 * self.cols,  # highest column estimate
            _EST_ERR_RAD / d_az,
            math.radians(self.elev_min_deg),
            1.0 / d_el,
            self.rows + 1.5,  # highest padded-row estimate
            _EST_ERR_RAD / d_el,
        )
        az_tab = np.stack([np.cos(az_edges), np.sin(az_edges)])
        el_tab = np.stack([np.cos(el_edges), np.sin(el_edges)])
        return scalars, az_tab, el_tab, col_of.astype(np.int64)


DEFAULT_CONFIG = PSTOConfig()


# ----------------------------------------------------------------------------------------------
# numba core: one projection (estimate, then snap), one aggregation kernel for every entry point.
# ``s, az_tab, el_tab, col_of`` are PSTOConfig._geometry. Rows are shifted by one in here, so that
# padded row 0 collects the points below the FOV and row rows + 1 those above, without a branch.
# The scalars travel as a tuple of floats and the tables as plain arguments, and the helpers are
# left to LLVM's inliner: arrays unpacked from a tuple, or passed to inline="always" helpers, cost
# a reference-count call per point.


@njit(cache=True, error_model="numpy")
def _atan2_estimate(y, x):
    """atan2(y, x) within 1.2e-5 rad (Abramowitz & Stegun 4.4.48 on an octant); NaN at (0, 0)."""
    ax = abs(x)
    ay = abs(y)
    a = (ay if ax > ay else ax) / (ax if ax > ay else ay)
    s = a * a
    r = a * (0.9998660 + s * (-0.3302995 + s * (0.1801410 + s * (-0.0851330 + s * 0.0208351))))
    # Selects rather than branches: the octant of a LiDAR point is random.
    r = 0.5 * math.pi - r if ay > ax else r
    r = math.pi - r if x < 0.0 else r
    return -r if y < 0.0 else r


@njit(cache=True, error_model="numpy")
def _estimate(x, y, z, s):
    """(range, fractional padded row, fractional column) of a point; branch-free so loops vectorise."""
    az_off, inv_daz, col_hi, _, el_min, inv_del, row_hi, _ = s
    r = math.sqrt(x * x + y * y + z * z)
    rho = math.sqrt(x * x + y * y)
    t_row = (_atan2_estimate(z, rho) - el_min) * inv_del + 1.0
    t_col = (_atan2_estimate(y, x) - az_off) * inv_daz
    # Clamp (NaN included) to where the edge tables are defined; far outside the FOV stays outside.
    t_row = t_row if t_row > 0.5 else 0.5
    t_row = t_row if t_row < row_hi else row_hi
    t_col = t_col if t_col > 0.0 else 0.0
    t_col = t_col if t_col < col_hi else col_hi
    return r, t_row, t_col


@njit(cache=True, error_model="numpy")
def _snap(t, eta, u, w, edges):
    """floor(t), decided by the exact side of direction (u, w) when t is within eta of an edge."""
    e = int(t + 0.5)
    if abs(t - e) < eta:  # rare (~0.2 % of points), hence a well-predicted branch
        return e - (edges[0, e] * w - edges[1, e] * u < 0.0)
    return int(t)


@njit(cache=True, error_model="numpy")
def _snap_bins(x, y, z, t_row, t_col, s, az_tab, el_tab, col_of):
    """(padded row in [0, rows+1], column in [0, cols)) from the estimates of ``_estimate``."""
    v = _snap(t_row, s[7], math.sqrt(x * x + y * y), z, el_tab)
    h = _snap(t_col, s[3], x, y, az_tab)
    return v, col_of[h + 1]


@njit(cache=True, error_model="numpy")
def _project_point(x, y, z, s, az_tab, el_tab, col_of):
    """(row, col, range) of one point; row = -1 when it is dropped (zero range, NaN/inf, FOV)."""
    r, t_row, t_col = _estimate(x, y, z, s)
    v, h = _snap_bins(x, y, z, t_row, t_col, s, az_tab, el_tab, col_of)
    rows = el_tab.shape[1] - 3
    if not (r > 0.0 and r < np.inf and v >= 1 and v <= rows):  # NaN fails every comparison
        return -1, -1, r
    return v - 1, h, r


@njit(cache=True, error_model="numpy")
def _project_kernel(pts, s, az_tab, el_tab, col_of):
    n = pts.shape[0]
    rows_idx = np.full(n, -1, np.int64)
    cols_idx = np.full(n, -1, np.int64)
    for i in range(n):
        v, h, _ = _project_point(pts[i, 0], pts[i, 1], pts[i, 2], s, az_tab, el_tab, col_of)
        if v >= 0:
            rows_idx[i] = v
            cols_idx[i] = h
    return rows_idx, cols_idx


_CHUNK = 256  # LiDAR points per estimate/scatter round: the scratch stays in L1


@njit(cache=True, nogil=True, error_model="numpy")
def _encode_kernel(
    lidar, offsets, evader, team, r_max, v_e, lam_e, v_t, lam_t, s, az_tab, el_tab, col_of, out
):
    """Fill out[b] (2, rows, cols) from lidar[offsets[b]:offsets[b+1]], evader[b] and team[b]."""
    rows = out.shape[2]
    cols = out.shape[3]
    near = np.empty((rows + 2) * cols)
    attract = np.empty(rows * cols)
    repel = np.empty(rows * cols)
    xs = np.empty(_CHUNK)
    ys = np.empty(_CHUNK)
    zs = np.empty(_CHUNK)
    t_row = np.empty(_CHUNK)
    t_col = np.empty(_CHUNK)
    r_eff = np.empty(_CHUNK)
    for b in range(out.shape[0]):
        # Empty cells hold r_max, so that r_max - near is exactly 0 there.
        near[:] = r_max
        attract[:] = 0.0
        repel[:] = 0.0
        for start in range(offsets[b], offsets[b + 1], _CHUNK):
            n = min(_CHUNK, offsets[b + 1] - start)
            # Structure of arrays first: LLVM vectorises the estimate loop on it, not on (N, 3).
            for j in range(n):
                xs[j] = lidar[start + j, 0]
                ys[j] = lidar[start + j, 1]
                zs[j] = lidar[start + j, 2]
            # No table look-up in here, so it vectorises; dropped points get range r_max, a no-op
            # for the min below, instead of a mispredicted branch.
            for j in range(n):
                r, t_row[j], t_col[j] = _estimate(xs[j], ys[j], zs[j], s)
                r_eff[j] = r if r > 0.0 and r < r_max else r_max
            for j in range(n):
                v, h = _snap_bins(xs[j], ys[j], zs[j], t_row[j], t_col[j], s, az_tab, el_tab, col_of)
                c = v * cols + h
                near[c] = r_eff[j] if r_eff[j] < near[c] else near[c]
        for k in range(evader.shape[1]):
            v, h, r = _project_point(
                evader[b, k, 0], evader[b, k, 1], evader[b, k, 2], s, az_tab, el_tab, col_of
            )
            if v >= 0:
                # psi > 0 always, so the zero fill doubles as "no point" for the max.
                attract[v * cols + h] = max(attract[v * cols + h], v_e / r * lam_e**k)
        for m in range(team.shape[1]):
            for k in range(team.shape[2]):
                v, h, r = _project_point(
                    team[b, m, k, 0], team[b, m, k, 1], team[b, m, k, 2], s, az_tab, el_tab, col_of
                )
                if v >= 0:
                    repel[v * cols + h] = min(repel[v * cols + h], -v_t / r * lam_t**k)
        for v in range(rows):
            for h in range(cols):
                out[b, 0, v, h] = r_max - near[(v + 1) * cols + h]
                out[b, 1, v, h] = attract[v * cols + h] + repel[v * cols + h]


# ----------------------------------------------------------------------------------------------
# Python front ends: shape checks and layout, then one kernel call.


def _shape_error(name: str, expected: str, got: tuple) -> ValueError:
    return ValueError(f"{name} must have shape {expected}, got {tuple(got)}")


def _as_lidar(points: object, name: str, expected: str, ndim: int) -> np.ndarray:
    """C-contiguous float32/float64 array (other dtypes become float64), shape-checked."""
    arr = np.asarray(points)
    if arr.dtype not in (np.float32, np.float64):
        arr = arr.astype(np.float64)
    if arr.ndim != ndim or arr.shape[-1] != 3:
        raise _shape_error(name, expected, arr.shape)
    return np.ascontiguousarray(arr)


def _as_intent(points: object | None, name: str, expected: str, lead: tuple, ndim: int) -> np.ndarray:
    """float64 array of shape lead + (..., 3); None gives an empty one."""
    if points is None:
        return np.zeros(lead + (0,) * (ndim - len(lead) - 1) + (3,))
    arr = np.ascontiguousarray(points, dtype=np.float64)
    if arr.ndim != ndim or arr.shape[-1] != 3 or arr.shape[: len(lead)] != lead:
        raise _shape_error(name, expected, arr.shape)
    return arr


def _run(
    lidar: np.ndarray,
    offsets: np.ndarray,
    evader: np.ndarray,
    team: np.ndarray,
    cfg: PSTOConfig,
    out: np.ndarray | None = None,
) -> np.ndarray:
    if out is None:
        out = np.empty((offsets.shape[0] - 1, 2, cfg.rows, cfg.cols), np.float32)
    _encode_kernel(
        lidar,
        offsets,
        evader,
        team,
        float(cfg.r_max),
        float(cfg.v_evader),
        float(cfg.lambda_evader),
        float(cfg.v_teammate),
        float(cfg.lambda_teammate),
        *cfg._geometry,
        out,
    )
    return out


_POOL: ThreadPoolExecutor | None = None


def _pool(workers: int) -> ThreadPoolExecutor:
    """A process-wide pool of at least ``workers`` threads (the kernel releases the GIL)."""
    global _POOL
    if _POOL is None or _POOL._max_workers < workers:
        _POOL = ThreadPoolExecutor(workers, thread_name_prefix="psto-encode")
    return _POOL


def _run_threaded(
    clouds: list[np.ndarray], evader: np.ndarray, team: np.ndarray, cfg: PSTOConfig, threads: int
) -> np.ndarray:
    """:func:`_run` with the agents split into ``threads`` groups encoded at once (each agent's
    grid depends on its own inputs only, so the result is the same bit for bit)."""
    batch = len(clouds)
    out = np.empty((batch, 2, cfg.rows, cfg.cols), np.float32)

    def work(a: int, b: int) -> None:
        lidar = clouds[a] if b - a == 1 else np.concatenate(clouds[a:b])
        offsets = np.concatenate([[0], np.cumsum([c.shape[0] for c in clouds[a:b]])]).astype(np.int64)
        _run(np.ascontiguousarray(lidar), offsets, evader[a:b], team[a:b], cfg, out[a:b])

    bounds = np.linspace(0, batch, min(threads, batch) + 1).round().astype(int)
    spans = list(zip(bounds[:-1].tolist(), bounds[1:].tolist()))
    futures = [_pool(len(spans) - 1).submit(work, a, b) for a, b in spans[1:]]
    work(*spans[0])
    for f in futures:
        f.result()
    return out


def project(
    points: np.ndarray, cfg: PSTOConfig = DEFAULT_CONFIG
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Projection Π of body-frame points (..., 3) onto the grid.

    Returns (rows_idx, cols_idx, valid_mask), each of shape points.shape[:-1]; the indices are
    int64 and -1 where the point is dropped (zero range, NaN/inf, elevation outside the FOV).
    No range limit applies here (r_max is the LiDAR channel's).
    """
    arr = np.asarray(points, dtype=np.float64)
    if arr.ndim < 1 or arr.shape[-1] != 3:
        raise _shape_error("points", "(..., 3)", arr.shape)
    flat = np.ascontiguousarray(arr.reshape(-1, 3))
    rows_idx, cols_idx = _project_kernel(flat, *cfg._geometry)
    lead = arr.shape[:-1]
    return rows_idx.reshape(lead), cols_idx.reshape(lead), (rows_idx >= 0).reshape(lead)


def encode(
    lidar_points: np.ndarray,
    evader_points: np.ndarray | None,
    teammate_points: np.ndarray | None,
    cfg: PSTOConfig = DEFAULT_CONFIG,
) -> np.ndarray:
    """PSTO observation (2, rows, cols) float32 of one agent.

    lidar_points: (N, 3) body-frame LiDAR points, N may be 0.
    evader_points: (K+1, 3) body-frame evader prediction, row k = step k (0 = current effective
        position), or None when there is none.
    teammate_points: (M, K+1, 3) body-frame teammate predictions, M may be 0, or None.
    Rows with a NaN/inf coordinate are dropped, in every input.
    """
    lidar = _as_lidar(lidar_points, "lidar_points", "(N, 3)", 2)
    evader = _as_intent(evader_points, "evader_points", "(K+1, 3)", (), 2)
    team = _as_intent(teammate_points, "teammate_points", "(M, K+1, 3)", (), 3)
    offsets = np.array([0, lidar.shape[0]], np.int64)
    return _run(lidar, offsets, evader[None], team[None], cfg)[0]


def encode_batch(
    lidar_points: np.ndarray | Sequence[np.ndarray],
    evader_points: np.ndarray | None,
    teammate_points: np.ndarray | None,
    cfg: PSTOConfig = DEFAULT_CONFIG,
    threads: int = 1,
) -> np.ndarray:
    """PSTO observations (B, 2, rows, cols) float32 of B agents, bitwise equal to ``encode`` per agent.

    lidar_points: (B, N, 3) padded with NaN rows, or a sequence of B arrays of shape (Ni, 3).
    evader_points: (B, K+1, 3), NaN rows where an agent has no evader point, or None.
    teammate_points: (B, M, K+1, 3), NaN-padded, or None.
    threads: encode up to this many agents at once, on threads (the same result; worth it for
    clouds of many thousand points, as a log replay has, not for the simulator's 720 rays).
    """
    if isinstance(lidar_points, (list, tuple)):
        clouds = [_as_lidar(p, f"lidar_points[{i}]", "(Ni, 3)", 2) for i, p in enumerate(lidar_points)]
        counts = [c.shape[0] for c in clouds]
        lidar = None
    else:
        padded = _as_lidar(lidar_points, "lidar_points", "(B, N, 3) or a list of B (Ni, 3) arrays", 3)
        clouds, counts = list(padded), [padded.shape[1]] * padded.shape[0]
        lidar = padded.reshape(-1, 3)
    batch = len(counts)
    evader = _as_intent(evader_points, "evader_points", f"(B, K+1, 3) with B={batch}", (batch,), 3)
    team = _as_intent(teammate_points, "teammate_points", f"(B, M, K+1, 3) with B={batch}", (batch,), 4)
    if threads > 1 and batch > 1:
        return _run_threaded(clouds, evader, team, cfg, threads)
    if lidar is None:
        lidar = np.concatenate(clouds) if clouds else np.zeros((0, 3))
    offsets = np.concatenate([[0], np.cumsum(counts, dtype=np.int64)]).astype(np.int64)
    return _run(np.ascontiguousarray(lidar), offsets, evader, team, cfg)


def extrapolate_constant_velocity(pos: np.ndarray, vel: np.ndarray, horizon: int, dt: float) -> np.ndarray:
    """Teammate prediction of eq. (9): p + v·k·Δt for k = 0..horizon, shape (..., horizon+1, 3).

    pos and vel (..., 3) broadcast against each other; k = 0 is the current position.
    """
    pos = np.asarray(pos, dtype=np.float64)
    vel = np.asarray(vel, dtype=np.float64)
    if pos.ndim < 1 or pos.shape[-1] != 3:
        raise _shape_error("pos", "(..., 3)", pos.shape)
    if vel.ndim < 1 or vel.shape[-1] != 3:
        raise _shape_error("vel", "(..., 3)", vel.shape)
    if isinstance(horizon, bool) or not isinstance(horizon, Integral) or horizon < 0:
        raise ValueError(f"horizon must be an integer >= 0, got {horizon!r}")
    if not (isinstance(dt, Real) and math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a finite number > 0, got {dt!r}")
    steps = np.arange(horizon + 1) * float(dt)
    return pos[..., None, :] + vel[..., None, :] * steps[:, None]
