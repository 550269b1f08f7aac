"""Simulated 2D LiDAR: sensor profiles and a fast, exact ray caster over the occupancy grid.

Why this method (chosen by measurement, see ``wallfollow bench sim``): a numba-compiled march that
sphere-traces through open space and switches to exact grid traversal (Amanatides-Woo) near
walls. Far from walls a beam jumps by its cell's free radius, the square-to-square distance from
the cell to the nearest blocked cell (``march_table``: one byte a cell); in a cell that touches a
blocked one (radius 0) it walks cell boundary by cell boundary. The result is the distance to the
first blocked cell the beam enters -- the same as the slow exact reference ``cast_rays_exact`` --
so no beam can graze past a corner.

The beams of a scan march breadth first (``_march_all``): every pass moves each beam in open space
by one jump, then each beam near a wall by one cell. One beam's march is a chain of dependent
table reads, so marching beams one after the other waits on memory at every step; a pass's reads
are independent and overlap in the CPU. That and the square-to-square radius made the caster
about 2.1x faster than the one-beam-at-a-time loop with a ``d - sqrt(2)`` radius it replaced.
Measured side by side with f1tenth_gym's ``ScanSimulator2D`` in one process (building_31, 1081
beams, 270 deg, 10 m, 2,000 free poses, the same walls; its code is not part of this project):
23.0 k scans/s against its 13.2 k (1.75x) on one core, 45.4 k with ``cast_batch`` on both cores
(3.45x its one core); ``wallfollow bench sim``: 0.041-0.045 ms median a scan on the three maps,
no error against the exact reference beyond float rounding (1e-13 m).

Obstacles (boxes, thin posts, a moving foot) are not rasterised: every beam is intersected
analytically with their circles and segments, so a 2 cm chair leg on a 5 cm map is still seen.

numba compiles with ``cache=True``: the machine code is written next to this file (``__pycache__``)
the first time and reused by every later process, so a service start does not recompile.
"""

from __future__ import annotations

import concurrent.futures
import math
import os
import threading
from dataclasses import dataclass

import numba
import numpy as np
from scipy.ndimage import binary_dilation, distance_transform_edt

from schemas import car
from sim_bridge.occupancy_map import OccupancyMap

@dataclass(frozen=True)
class LidarProfile:
    name: str
    beams: int
    fov: float
    """Field of view (rad), centred on the x axis."""
    rate_hz: float
    range_min: float
    range_max: float
    noise_std: float = 0.0
    dropout: float = 0.0
    """Probability that a beam returns nothing (+inf)."""
    accuracy: float = 0.0
    """Datasheet range accuracy class, +- m (UST-10LX: 0.04); used by ``datasheet_noise``."""
    datasheet_noise: bool = False
    """Range noise from the datasheet instead of ``noise_std``: Gaussian with sigma accuracy / 2
    (95 % within the accuracy class), clipped to +- accuracy."""
    time_increment: float = 0.0
    """s between beams; > 0 gives per-beam motion distortion (beam i is taken at stamp + i * this,
    from where the car is then). ``spin_time_increment()`` is the spinning mirror's value."""
    burst_rate: float = 0.0
    """Mean number of dropout bursts per scan (Poisson); each a run of NaN beams."""
    burst_length: float = 8.0
    """Mean beams per burst (geometric, at least 1)."""
    faults: tuple = ()
    """(kind, at, duration) sensor faults: ``frozen`` re-sends the last scan (same stamp and
    ranges) from sim time ``at`` for ``duration`` s; ``blind`` makes every beam invalid (NaN)."""

    def spin_time_increment(self) -> float:
        """Beam-to-beam time of a mirror turning once per scan: angle_increment / (2 pi rate)."""
        return self.angle_increment / (2.0 * math.pi * self.rate_hz)

    @property
    def angle_min(self) -> float:
        return -self.fov / 2.0

    @property
    def angle_increment(self) -> float:
        return self.fov / (self.beams - 1)

    def angles(self) -> np.ndarray:
        """Exact beam angles: angle_min + i * angle_increment (as LaserScan.angles())."""
        return self.angle_min + np.arange(self.beams, dtype=np.float64) * self.angle_increment


PROFILES = {
    "ust10lx": LidarProfile("ust10lx", beams=1081, fov=math.radians(270.0), rate_hz=40.0, range_min=0.06, range_max=10.0, accuracy=car.LIDAR_ACCURACY_M),
    "mit_sim": LidarProfile("mit_sim", beams=100, fov=4.71, rate_hz=50.0, range_min=0.0, range_max=10.0, noise_std=0.01),
}
"""``ust10lx``: Hokuyo UST-10LX datasheet (0.25 deg steps, accuracy +-40 mm). ``mit_sim``: the MIT
racecar simulator (no datasheet: its accuracy is its own sigma 0.01 m)."""


_STEPS_PER_CELL = 4
"""Free radii are stored in quarter cells, so the whole march table is one byte per cell."""
_WALK, _BLOCKED = 1, 0


def march_table(grid: OccupancyMap) -> np.ndarray:
    """uint8 per cell: 0 blocked, 1 "walk cell by cell", v >= 2 "jump (v - 2) / 4 cells".

    The jump is the cell's free radius: the distance from the cell (any point of it) to the nearest
    blocked cell, off-map cells counted as blocked, measured square to square. That is the
    centre-to-centre distance transform of the blocked cells grown by one cell on every side
    (the gap between two unit squares whose centres are (dx, dy) apart is
    hypot(max(|dx| - 1, 0), max(|dy| - 1, 0))), rounded down to a quarter cell and capped at 63
    cells; 1 cell more than the centre distance to a wall straight ahead, where ``d - sqrt(2)``
    gave 0.6 of that. Cells whose radius is under half a cell walk. One byte a cell keeps the
    table in cache: the march is bound by memory latency, and this measured about 10 % faster than
    reading the float32 field. Computed once per map and kept on it.
    """
    table = getattr(grid, "_march_table", None)
    if table is None:
        grown = binary_dilation(np.pad(grid.blocked, 1, constant_values=True), np.ones((3, 3), dtype=bool))
        free_radius = distance_transform_edt(~grown)[1:-1, 1:-1]
        q = np.floor(_STEPS_PER_CELL * (free_radius - 1e-6))
        q = np.clip(q, 0, 253)
        table = np.where(grid.blocked, _BLOCKED, np.where(q >= _STEPS_PER_CELL // 2, q + 2, _WALK)).astype(np.uint8)
        table = np.ascontiguousarray(table)
        grid._march_table = table  # type: ignore[attr-defined]
    return table


@numba.njit(cache=True, nogil=True, fastmath=True, error_model="numpy")
def _march(table, ox, oy, dx, dy, t, limit, unknown, wall_outside):
    """Cells from grid point (ox, oy) along unit (dx, dy) to the first blocked cell, from distance t
    on (t = 0 or a point in open space); inf past limit. One beam alone: ``_march_all`` does the
    same for many beams at once, and calls this for the rare beam that starts off the map or in a wall.
    Off the map is a wall with ``wall_outside``, else no return (inf); so is a blocked cell marked
    in ``unknown`` (a (rows, cols) bool array, or (0, 0) when every blocked cell is a wall)."""
    check_unknown = unknown.shape[0] > 0
    rows, cols = table.shape
    step_c = 1 if dx > 0.0 else -1
    step_r = 1 if dy > 0.0 else -1
    dtc = 1.0 / abs(dx) if dx != 0.0 else np.inf
    dtr = 1.0 / abs(dy) if dy != 0.0 else np.inf
    while t <= limit:
        px = ox + t * dx
        py = oy + t * dy
        if px < 0.0 or py < 0.0:
            return t if wall_outside else np.inf  # off the map
        col = int(px)
        row = int(py)
        if col >= cols or row >= rows:
            return t if wall_outside else np.inf
        v = table[row, col]
        if v == _BLOCKED:
            return np.inf if check_unknown and unknown[row, col] else t
        if v != _WALK:
            t += (v - 2) * (1.0 / _STEPS_PER_CELL)
            continue
        # near a wall: exact cell-by-cell traversal (Amanatides-Woo) with integer cell indices, so
        # a point on a cell boundary can never stall the march
        if dx > 0.0:
            tmc = t + (col + 1 - px) / dx
        elif dx < 0.0:
            tmc = t + (col - px) / dx
        else:
            tmc = np.inf
        if dy > 0.0:
            tmr = t + (row + 1 - py) / dy
        elif dy < 0.0:
            tmr = t + (row - py) / dy
        else:
            tmr = np.inf
        while True:
            if tmc < tmr:
                t = tmc
                col += step_c
                tmc += dtc
            else:
                t = tmr
                row += step_r
                tmr += dtr
            if t > limit:
                return np.inf
            if col < 0 or col >= cols or row < 0 or row >= rows:
                return t if wall_outside else np.inf
            v = table[row, col]
            if v == _BLOCKED:
                return np.inf if check_unknown and unknown[row, col] else t
            if v != _WALK:
                # open space again: jump from this cell (its radius holds on its boundary too)
                t += (v - 2) * (1.0 / _STEPS_PER_CELL)
                break
    return np.inf


@numba.njit(cache=True, nogil=True, fastmath=True, error_model="numpy")
def _march_all(table, oxs, oys, s, dxs, dys, limit, unknown, wall_outside, out, ts, tmcs, tmrs, cells, jl, wl, sl):
    """Grid distance (cells) of every beam i from grid point (oxs[i * s], oys[i * s]) (s = 0: one
    origin for all) along unit
    (dxs[i], dys[i]) to the first blocked cell it enters; inf past ``limit``. Off the map is a wall
    with ``wall_outside``, else no return (inf); so is a blocked cell marked in ``unknown`` (a
    (rows, cols) bool array, or (0, 0) when every blocked cell is a wall).

    Breadth first: each pass moves every beam that is in open space by one jump, then every beam
    that is near a wall by one cell, so the beams' table look-ups are independent of each other
    and overlap in the CPU (one beam's march is a chain of dependent memory reads). ``ts``,
    ``tmcs``, ``tmrs`` (float), ``cells`` ((n, 2) int) and ``jl``, ``wl``, ``sl`` (int) are scratch
    of at least n entries."""
    n = dxs.size
    check_unknown = unknown.shape[0] > 0
    rows, cols = table.shape
    t0 = 0.0
    if s == 0 and 0.0 <= oxs[0] < cols and 0.0 <= oys[0] < rows and table[int(oys[0]), int(oxs[0])] >= 2:
        # one origin: every beam's first jump is the same
        t0 = (table[int(oys[0]), int(oxs[0])] - 2) * (1.0 / _STEPS_PER_CELL)
    if t0 > limit:
        for i in range(n):
            out[i] = np.inf
        return
    # the beams in open space, compacted after every pass: t, direction and beam index side by
    # side, so a pass reads them in order
    jt, jdx, jdy = ts, tmcs, tmrs
    for i in range(n):
        jt[i] = t0
        jdx[i] = dxs[i]
        jdy[i] = dys[i]
        jl[i] = i
    tc = np.empty(n)  # walk state of beam i: next column / row boundary
    tr = np.empty(n)
    ox = oxs[0]
    oy = oys[0]
    mj = n  # beams in open space: jump by the cell's free radius
    mw = 0  # beams near a wall: exact cell-by-cell traversal (Amanatides-Woo)
    ms = 0  # a start off the map or in a wall: the rest of the beam alone
    while mj > 0 or mw > 0:
        while mj > 0:
            w = 0
            for j in range(mj):
                i = jl[j]
                t = jt[j]
                dx = jdx[j]
                dy = jdy[j]
                if s:
                    ox = oxs[i]
                    oy = oys[i]
                px = ox + t * dx
                py = oy + t * dy
                col = int(px)
                row = int(py)
                if px >= 0.0 and py >= 0.0 and col < cols and row < rows:
                    v = table[row, col]
                    if v >= 2:
                        t += (v - 2) * (1.0 / _STEPS_PER_CELL)
                        if t <= limit:
                            jt[w] = t
                            jdx[w] = dx
                            jdy[w] = dy
                            jl[w] = i
                            w += 1
                        else:
                            out[i] = np.inf
                        continue
                    if v == _WALK:
                        # integer cell indices from here on, so a point on a cell boundary can
                        # never stall the walk
                        if dx > 0.0:
                            tc[i] = t + (col + 1 - px) / dx
                        elif dx < 0.0:
                            tc[i] = t + (col - px) / dx
                        else:
                            tc[i] = np.inf
                        if dy > 0.0:
                            tr[i] = t + (row + 1 - py) / dy
                        elif dy < 0.0:
                            tr[i] = t + (row - py) / dy
                        else:
                            tr[i] = np.inf
                        cells[i, 0] = col
                        cells[i, 1] = row
                        wl[mw] = i
                        mw += 1
                        continue
                out[i] = t  # the start of the rest of this beam, alone
                sl[ms] = i
                ms += 1
            mj = w
        w = 0
        for j in range(mw):
            i = wl[j]
            col = cells[i, 0]
            row = cells[i, 1]
            tmc = tc[i]
            tmr = tr[i]
            if tmc < tmr:
                t = tmc
                col += 1 if dxs[i] > 0.0 else -1
                tc[i] = tmc + 1.0 / abs(dxs[i])
            else:
                t = tmr
                row += 1 if dys[i] > 0.0 else -1
                tr[i] = tmr + 1.0 / abs(dys[i])
            if t > limit:
                out[i] = np.inf
            elif col < 0 or col >= cols or row < 0 or row >= rows:
                out[i] = t if wall_outside else np.inf
            else:
                v = table[row, col]
                if v == _BLOCKED:
                    out[i] = np.inf if check_unknown and unknown[row, col] else t
                elif v == _WALK:
                    cells[i, 0] = col
                    cells[i, 1] = row
                    wl[w] = i
                    w += 1
                else:
                    # open space again: jump from this cell (its radius holds on its boundary too)
                    t += (v - 2) * (1.0 / _STEPS_PER_CELL)
                    if t <= limit:
                        jt[mj] = t
                        jdx[mj] = dxs[i]
                        jdy[mj] = dys[i]
                        jl[mj] = i
                        mj += 1
                    else:
                        out[i] = np.inf
        mw = w
    for j in range(ms):
        i = sl[j]
        out[i] = _march(table, oxs[i * s], oys[i * s], dxs[i], dys[i], out[i], limit, unknown, wall_outside)


@numba.njit(cache=True, nogil=True, fastmath=True, error_model="numpy")
def _scratch(n):
    return (np.empty(n), np.empty(n), np.empty(n), np.empty(n), np.empty(n), np.empty((n, 2), np.int64),
            np.empty(n, np.int64), np.empty(n, np.int64), np.empty(n, np.int64))


@numba.njit(cache=True, nogil=True, fastmath=True, error_model="numpy")
def _cast(table, oxs, oys, yaws, cos_a, sin_a, limit, max_range, circles, segments, wxs, wys, map_yaw, res, out, unknown,
          wall_outside, scratch):
    """All beams (beam i from grid origin (oxs[i], oys[i]) at grid heading yaws[i] + a_i, or from
    the one origin and heading in length-1 arrays): grid march, then the analytic obstacle hits in
    the map frame (metres, from map-frame (wxs[i], wys[i])); ranges past max_range are inf."""
    n = cos_a.size
    s = 1 if oxs.size > 1 else 0
    dxs, dys, ts, tmcs, tmrs, cells, jl, wl, sl = scratch
    if s == 0:
        cy, sy = math.cos(yaws[0]), math.sin(yaws[0])
        for i in range(n):
            dxs[i] = cy * cos_a[i] - sy * sin_a[i]
            dys[i] = sy * cos_a[i] + cy * sin_a[i]
    else:
        for i in range(n):
            cy, sy = math.cos(yaws[i]), math.sin(yaws[i])
            dxs[i] = cy * cos_a[i] - sy * sin_a[i]
            dys[i] = sy * cos_a[i] + cy * sin_a[i]
    _march_all(table, oxs, oys, s, dxs, dys, limit, unknown, wall_outside, out, ts, tmcs, tmrs, cells, jl, wl, sl)
    obstacles = circles.shape[0] > 0 or segments.shape[0] > 0
    cw, sw = math.cos(yaws[0] + map_yaw), math.sin(yaws[0] + map_yaw)
    for i in range(n):
        r = out[i] * res
        if obstacles:
            if s == 1:
                cw, sw = math.cos(yaws[i] + map_yaw), math.sin(yaws[i] + map_yaw)
            wx = wxs[i * s]
            wy = wys[i * s]
            # map-frame direction of this beam
            ux = cw * cos_a[i] - sw * sin_a[i]
            uy = sw * cos_a[i] + cw * sin_a[i]
            for k in range(circles.shape[0]):
                cx = circles[k, 0] - wx
                cyk = circles[k, 1] - wy
                rad = circles[k, 2]
                b = cx * ux + cyk * uy
                c = cx * cx + cyk * cyk - rad * rad
                if c <= 0.0:
                    r = 0.0  # the laser is inside the post
                    continue
                disc = b * b - c
                if disc >= 0.0 and b > 0.0:
                    hit = b - math.sqrt(disc)
                    if hit < r:
                        r = hit
            for k in range(segments.shape[0]):
                ax = segments[k, 0] - wx
                ay = segments[k, 1] - wy
                ex = segments[k, 2] - segments[k, 0]
                ey = segments[k, 3] - segments[k, 1]
                den = ux * ey - uy * ex
                if den == 0.0:
                    continue
                hit = (ax * ey - ay * ex) / den
                s_ = (ax * uy - ay * ux) / den
                if hit >= 0.0 and 0.0 <= s_ <= 1.0 and hit < r:
                    r = hit
        out[i] = np.inf if r > max_range else r


@numba.njit(cache=True, nogil=True, fastmath=True, error_model="numpy")
def _cast_one(table, gx, gy, yaw, cos_a, sin_a, limit, max_range, circles, segments, wx, wy, map_yaw, res, unknown, wall_outside):
    """One scan from one pose (scalars): the hot path of ``cast_beams``."""
    out = np.empty(cos_a.size)
    _cast(table, np.array([gx]), np.array([gy]), np.array([yaw]), cos_a, sin_a, limit, max_range, circles, segments,
          np.array([wx]), np.array([wy]), map_yaw, res, out, unknown, wall_outside, _scratch(cos_a.size))
    return out


@numba.njit(cache=True, nogil=True, fastmath=True, error_model="numpy")
def _cast_poses(table, gxs, gys, yaws, cos_a, sin_a, limit, max_range, circles, segments, wxs, wys, map_yaw, res, out, unknown,
                wall_outside):
    """One whole scan per pose: row k of ``out`` from grid origin (gxs[k], gys[k]), heading yaws[k]."""
    scratch = _scratch(cos_a.size)
    for k in range(gxs.size):
        _cast(table, gxs[k:k + 1], gys[k:k + 1], yaws[k:k + 1], cos_a, sin_a, limit, max_range, circles, segments,
              wxs[k:k + 1], wys[k:k + 1], map_yaw, res, out[k], unknown, wall_outside, scratch)


_NO_UNKNOWN = np.zeros((0, 0), dtype=np.bool_)


def _outside(grid: OccupancyMap) -> tuple[np.ndarray, bool]:
    """(unknown mask or (0, 0), off-map is a wall) for the map's ``lidar_outside``."""
    if getattr(grid, "lidar_outside", "wall") == "wall":
        return _NO_UNKNOWN, True
    return (_NO_UNKNOWN if grid.unknown is None else grid.unknown), False


_NO_CIRCLES = np.zeros((0, 3))
_NO_SEGMENTS = np.zeros((0, 4))


def cast_rays(
    grid: OccupancyMap, x: float, y: float, angles: np.ndarray, max_range: float,
    circles: np.ndarray | None = None, segments: np.ndarray | None = None, yaw: float = 0.0,
) -> np.ndarray:
    """Ranges (m) from map-frame point (x, y) along map-frame headings ``yaw + angles``; inf beyond
    max_range. Off the map counts as a wall.

    ``circles`` (k, 3: x, y, radius) and ``segments`` (k, 4: x0, y0, x1, y1) are obstacles in the
    map frame, intersected exactly. Pass the fixed beam angles and the heading separately (``yaw``)
    so the per-beam trigonometry is a table; the Simulator caches the tables.
    """
    angles = np.asarray(angles, dtype=np.float64)
    return cast_beams(grid, x, y, yaw, np.cos(angles), np.sin(angles), max_range, circles, segments)


def _obstacles(circles, segments):
    return (_NO_CIRCLES if circles is None else np.ascontiguousarray(circles, dtype=np.float64),
            _NO_SEGMENTS if segments is None else np.ascontiguousarray(segments, dtype=np.float64))


def cast_beams(
    grid: OccupancyMap, x: float, y: float, yaw: float, cos_a: np.ndarray, sin_a: np.ndarray,
    max_range: float, circles: np.ndarray | None = None, segments: np.ndarray | None = None,
) -> np.ndarray:
    """``cast_rays`` with precomputed cos/sin of the beam angles (the hot path: scalar arithmetic
    here, everything else in one compiled call)."""
    x, y = float(x), float(y)
    ox, oy, map_yaw = grid.origin
    dx, dy = x - ox, y - oy
    res = grid.resolution
    gx = (grid._cos * dx + grid._sin * dy) / res  # grid.world_to_grid, as scalars
    gy = (-grid._sin * dx + grid._cos * dy) / res
    table = grid._march_table if hasattr(grid, "_march_table") else march_table(grid)
    return _cast_one(
        table, gx, gy, float(yaw) - map_yaw, cos_a, sin_a, max_range / res, float(max_range),
        _NO_CIRCLES if circles is None else np.ascontiguousarray(circles, dtype=np.float64),
        _NO_SEGMENTS if segments is None else np.ascontiguousarray(segments, dtype=np.float64),
        x, y, map_yaw, res, *_outside(grid),
    )


def cast_beams_moving(
    grid: OccupancyMap, xs: np.ndarray, ys: np.ndarray, yaws: np.ndarray, cos_a: np.ndarray, sin_a: np.ndarray,
    max_range: float, circles: np.ndarray | None = None, segments: np.ndarray | None = None,
) -> np.ndarray:
    """``cast_beams`` with one laser pose per beam (map-frame x, y, yaw arrays)."""
    xs, ys, yaws = (np.ascontiguousarray(a, dtype=np.float64) for a in (xs, ys, yaws))
    gx, gy = grid.world_to_grid(xs, ys)
    out = np.empty(cos_a.shape, dtype=np.float64)
    _cast(
        march_table(grid), np.ascontiguousarray(gx, dtype=np.float64), np.ascontiguousarray(gy, dtype=np.float64),
        yaws - grid.origin[2], cos_a, sin_a, max_range / grid.resolution, float(max_range), *_obstacles(circles, segments),
        xs, ys, grid.origin[2], grid.resolution, out, *_outside(grid), _scratch(cos_a.size),
    )
    return out


_POOL: concurrent.futures.ThreadPoolExecutor | None = None
_POOL_SIZE = 0
_POOL_LOCK = threading.Lock()


def _pool(size: int) -> concurrent.futures.ThreadPoolExecutor:
    """``cast_batch``'s helper threads: one pool for the process instead of a pool started and
    joined on every call (measured 2.7 ms against 0.2 ms for a 2-pose call on both cores, loaded
    machine). Its threads start only as calls need them, so the cap is generous; a call asking for
    more than the cap replaces the pool without shutting the old one, which a concurrent call may
    still be submitting to (its idle threads end when it is collected). A forked child starts
    without it (its threads do not survive the fork)."""
    global _POOL, _POOL_SIZE
    with _POOL_LOCK:
        if _POOL is None or _POOL_SIZE < size:
            _POOL_SIZE = max(size, 32)
            _POOL = concurrent.futures.ThreadPoolExecutor(_POOL_SIZE, thread_name_prefix="cast_batch")
        return _POOL


def _forget_pool() -> None:
    global _POOL, _POOL_SIZE, _POOL_LOCK
    _POOL, _POOL_SIZE, _POOL_LOCK = None, 0, threading.Lock()


os.register_at_fork(after_in_child=_forget_pool)


def cast_batch(
    grid: OccupancyMap, poses: np.ndarray, cos_a: np.ndarray, sin_a: np.ndarray, max_range: float,
    circles: np.ndarray | None = None, segments: np.ndarray | None = None, threads: int | None = None,
) -> np.ndarray:
    """Scans from many laser poses in one call: (n, 3) map-frame x, y, yaw -> (n, beams) ranges,
    each row equal to ``cast_beams`` at that pose.

    For evaluation throughput (many cars, many candidate poses): the poses are split into chunks
    that ``threads`` threads (default: every core this process may use) take in turn, and the
    numba caster releases the GIL, so the chunks run on the cores at once."""
    poses = np.ascontiguousarray(poses, dtype=np.float64).reshape(-1, 3)
    n = poses.shape[0]
    out = np.empty((n, cos_a.size), dtype=np.float64)
    if n == 0:
        return out
    gx, gy = grid.world_to_grid(poses[:, 0], poses[:, 1])
    gx, gy = np.ascontiguousarray(gx, dtype=np.float64), np.ascontiguousarray(gy, dtype=np.float64)
    yaws = np.ascontiguousarray(poses[:, 2] - grid.origin[2])
    wx, wy = np.ascontiguousarray(poses[:, 0]), np.ascontiguousarray(poses[:, 1])
    table = march_table(grid)
    obstacles = _obstacles(circles, segments)
    outside = _outside(grid)
    cos_a, sin_a = np.ascontiguousarray(cos_a, dtype=np.float64), np.ascontiguousarray(sin_a, dtype=np.float64)

    def run(lo: int, hi: int) -> None:
        _cast_poses(table, gx[lo:hi], gy[lo:hi], yaws[lo:hi], cos_a, sin_a, max_range / grid.resolution, float(max_range),
                    *obstacles, wx[lo:hi], wy[lo:hi], grid.origin[2], grid.resolution, out[lo:hi], *outside)

    workers = max(1, min(n, threads or len(os.sched_getaffinity(0))))
    if workers == 1:
        run(0, n)
    else:
        # eight chunks a thread, taken in turn: a thread whose core is busy with something else
        # takes fewer, instead of the whole batch waiting for its one half
        bounds = np.linspace(0, n, min(n, 8 * workers) + 1).astype(int)
        chunks = iter(zip(bounds[:-1].tolist(), bounds[1:].tolist()))
        lock = threading.Lock()

        def take() -> None:
            while True:
                with lock:
                    chunk = next(chunks, None)
                if chunk is None:
                    return
                run(*chunk)

        # this thread is one of the workers; the others come from a pool kept for the process
        futures = [f for f in (_pool(workers - 1).submit(take) for _ in range(workers - 1))]
        take()
        for f in futures:
            f.result()
    return out


def cast_rays_exact(grid: OccupancyMap, x: float, y: float, angles: np.ndarray, max_range: float) -> np.ndarray:
    """Slow reference: plain Python Amanatides-Woo traversal of every cell a beam crosses.

    Used by the golden tests; it shares no stepping logic with the fast caster.
    """
    gx, gy = (float(v) for v in grid.world_to_grid(x, y))
    rows, cols = grid.blocked.shape
    limit = max_range / grid.resolution
    out = np.full(np.shape(angles), np.inf)
    for i, a in enumerate(np.asarray(angles, dtype=np.float64)):
        th = a - grid.origin[2]
        dx, dy = math.cos(th), math.sin(th)
        col, row = math.floor(gx), math.floor(gy)
        step_c = 1 if dx > 0 else -1
        step_r = 1 if dy > 0 else -1
        t_max_c = ((col + (dx > 0)) - gx) / dx if dx != 0 else math.inf
        t_max_r = ((row + (dy > 0)) - gy) / dy if dy != 0 else math.inf
        t_delta_c = abs(1.0 / dx) if dx != 0 else math.inf
        t_delta_r = abs(1.0 / dy) if dy != 0 else math.inf
        t = 0.0
        while t <= limit:
            if not (0 <= col < cols and 0 <= row < rows) or grid.blocked[row, col]:
                inside = 0 <= col < cols and 0 <= row < rows
                unseen = grid.lidar_outside == "no_return" and (not inside or (grid.unknown is not None and grid.unknown[row, col]))
                out[i] = math.inf if unseen else t * grid.resolution
                break
            if t_max_c < t_max_r:
                t, col, t_max_c = t_max_c, col + step_c, t_max_c + t_delta_c
            else:
                t, row, t_max_r = t_max_r, row + step_r, t_max_r + t_delta_r
    out[out > max_range] = np.inf
    return out


def warm_up() -> float:
    """Compile (first time on this machine) or load the cached caster; returns the seconds it took.
    ``python -m sim_bridge.lidar`` does this, e.g. in an image build, so no service pays for it."""
    import time

    t = time.perf_counter()
    grid = OccupancyMap("warm", 0.05, (0.0, 0.0, 0.0), np.pad(np.zeros((8, 8), dtype=bool), 1, constant_values=True))
    cast_rays(grid, 0.25, 0.25, np.linspace(-1.0, 1.0, 5), 10.0, circles=np.array([[0.4, 0.25, 0.01]]),
              segments=np.array([[0.1, 0.1, 0.2, 0.2]]))
    cast_rays(grid, 0.25, 0.25, np.linspace(-1.0, 1.0, 5), 10.0)
    a = np.linspace(-1.0, 1.0, 5)
    cast_batch(grid, np.array([[0.25, 0.25, 0.0], [0.3, 0.2, 1.0]]), np.cos(a), np.sin(a), 10.0, threads=1)
    cast_beams_moving(grid, np.full(5, 0.25), np.full(5, 0.25), np.zeros(5), np.cos(a), np.sin(a), 10.0)
    return time.perf_counter() - t


if __name__ == "__main__":
    print(f"sim_bridge.lidar: ray caster ready in {warm_up():.2f} s (numba cache: {numba.config.CACHE_DIR or 'next to lidar.py'})")
