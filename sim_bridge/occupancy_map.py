"""ROS map_server maps: YAML metadata plus a PNG/PGM image, as an occupancy grid with a distance field.

Convention (map_server): occupancy p = (255 - pixel) / 255 (or pixel / 255 with negate: 1);
p > occupied_thresh is a wall, p < free_thresh is free, anything between is unknown and counts as a
wall (as in the MIT racecar simulator). ``origin`` is the map-frame pose [x, y, yaw] of the lower-left
pixel; image row 0 is the top of the map.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml
from PIL import Image
from scipy.ndimage import distance_transform_edt

MAPS_DIR = Path(__file__).resolve().parent / "maps"
LIDAR_OUTSIDE = ("wall", "no_return")
LIDAR_OUTSIDE_DEFAULTS = {"building_31": "wall", "stata_basement": "wall", "basement_hallways_5cm": "wall"}
"""Shipped maps without a ``lidar_outside`` key. The MIT maps' outlines are open (19.7 % of beams
from random free poses on building_31 end at the image edge), so ``no_return`` is the realistic
choice there, but it changes the report suite's and the demo's scans: they keep ``wall`` (the
MIT simulator's behaviour) until their golden numbers are re-baselined; pick ``no_return`` per run
with SimParams ``lidar_outside`` or a scenario's ``lidar.outside``. Any other map: ``wall``."""


class MapError(ValueError):
    """A map file that cannot be used; the text says which and why."""


@dataclass
class OccupancyMap:
    name: str
    resolution: float
    """Metres per cell."""
    origin: tuple[float, float, float]
    """Map-frame pose (x, y, yaw) of the lower-left corner of cell (row=height-1, col=0)."""
    blocked: np.ndarray
    """bool (rows, cols), row 0 at the *bottom* (max row index = top of the image); True = wall or unknown."""
    unknown: np.ndarray | None = None
    """bool (rows, cols) like ``blocked``: the unknown cells (neither free nor occupied); None: none."""
    lidar_outside: str = "wall"
    """What the LiDAR sees in unknown and off-map cells: ``wall`` (a return there, as the MIT racecar
    simulator does) or ``no_return`` (+inf: an open outline is open). The footprint treats them as
    walls either way. From the map YAML's ``lidar_outside`` key, else ``LIDAR_OUTSIDE_DEFAULTS``."""
    distance: np.ndarray = field(init=False, repr=False)
    """float32 (rows, cols): distance in cells from each cell centre to the nearest blocked cell centre,
    where the cells just outside the map count as blocked (off the map is a wall)."""

    def __post_init__(self) -> None:
        self.blocked = np.ascontiguousarray(self.blocked, dtype=bool)
        padded = np.pad(~self.blocked, 1, constant_values=False)
        self.distance = np.ascontiguousarray(distance_transform_edt(padded)[1:-1, 1:-1], dtype=np.float32)
        self._cos = math.cos(self.origin[2])
        self._sin = math.sin(self.origin[2])

    @property
    def shape(self) -> tuple[int, int]:
        return self.blocked.shape

    def world_to_grid(self, x: np.ndarray | float, y: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        """Map-frame metres -> continuous grid coordinates (col, row) in cells, row counted from the bottom."""
        dx = np.asarray(x, dtype=np.float64) - self.origin[0]
        dy = np.asarray(y, dtype=np.float64) - self.origin[1]
        gx = (self._cos * dx + self._sin * dy) / self.resolution
        gy = (-self._sin * dx + self._cos * dy) / self.resolution
        return gx, gy

    def grid_to_world(self, gx: np.ndarray | float, gy: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        gx = np.asarray(gx, dtype=np.float64) * self.resolution
        gy = np.asarray(gy, dtype=np.float64) * self.resolution
        return self.origin[0] + self._cos * gx - self._sin * gy, self.origin[1] + self._sin * gx + self._cos * gy

    def is_blocked(self, x: np.ndarray | float, y: np.ndarray | float) -> np.ndarray:
        """True where the map-frame point is a wall, unknown, or off the map."""
        gx, gy = self.world_to_grid(x, y)
        col = np.floor(gx).astype(np.int64)
        row = np.floor(gy).astype(np.int64)
        rows, cols = self.blocked.shape
        inside = (col >= 0) & (col < cols) & (row >= 0) & (row < rows)
        out = np.ones(np.shape(col), dtype=bool)
        out[inside] = self.blocked[row[inside], col[inside]]
        return out

    def clearance(self, x: float, y: float) -> float:
        """Distance (m) from a map-frame point's cell centre to the nearest wall cell centre; 0 off
        the map. Scalar arithmetic: the simulator asks it at every collision sub-step."""
        dx, dy = x - self.origin[0], y - self.origin[1]
        col = math.floor((self._cos * dx + self._sin * dy) / self.resolution)
        row = math.floor((-self._sin * dx + self._cos * dy) / self.resolution)
        rows, cols = self.blocked.shape
        if not (0 <= col < cols and 0 <= row < rows):
            return 0.0
        return float(self.distance[row, col]) * self.resolution


def load_map(name_or_path: str | Path) -> OccupancyMap:
    """Load a shipped map by name (``building_31``, ``generated/loop``) or any map_server YAML by path."""
    path = Path(name_or_path)
    if not path.suffix:
        candidates = [MAPS_DIR / f"{path}.yaml", MAPS_DIR / f"{path}.yml"]
        found = [c for c in candidates if c.exists()]
        if not found:
            known = sorted(str(p.relative_to(MAPS_DIR).with_suffix("")) for p in MAPS_DIR.glob("**/*.y*ml"))
            raise MapError(f"no map named {str(name_or_path)!r}; shipped maps: {', '.join(known)}")
        path = found[0]
    if not path.exists():
        raise MapError(f"map file {path} does not exist")
    try:
        meta = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise MapError(f"{path}: not valid YAML: {exc}") from None
    for key in ("image", "resolution", "origin"):
        if not isinstance(meta, dict) or key not in meta:
            raise MapError(f"{path}: missing '{key}'")
    resolution = float(meta["resolution"])
    if not resolution > 0:
        raise MapError(f"{path}: resolution must be > 0, got {resolution}")
    origin = [float(v) for v in meta["origin"]]
    if len(origin) != 3:
        raise MapError(f"{path}: origin must be [x, y, yaw], got {meta['origin']}")
    negate = int(meta.get("negate", 0))
    free_thresh = float(meta.get("free_thresh", 0.196))
    occupied_thresh = float(meta.get("occupied_thresh", 0.65))
    if not 0.0 <= free_thresh <= occupied_thresh <= 1.0:
        raise MapError(f"{path}: need 0 <= free_thresh ({free_thresh}) <= occupied_thresh ({occupied_thresh}) <= 1")
    # Occupied (p > occupied_thresh) and unknown (in between) are both walls here, so only
    # free_thresh decides which cells are free.
    image_path = (path.parent / meta["image"]).resolve()
    if not image_path.exists():
        raise MapError(f"{path}: image {image_path} does not exist")
    with Image.open(image_path) as image:
        pixels = np.asarray(image.convert("L"), dtype=np.float64)
    occupancy = pixels / 255.0 if negate else (255.0 - pixels) / 255.0
    free = occupancy < free_thresh
    blocked_top_down = ~free  # occupied and unknown are both walls
    unknown_top_down = ~free & ~(occupancy > occupied_thresh)
    name = _map_name(path)
    outside = meta.get("lidar_outside", LIDAR_OUTSIDE_DEFAULTS.get(name, "wall"))
    if outside not in LIDAR_OUTSIDE:
        raise MapError(f"{path}: lidar_outside must be one of {', '.join(LIDAR_OUTSIDE)}, got {outside!r}")
    return OccupancyMap(
        name=name, resolution=resolution, origin=(origin[0], origin[1], origin[2]),
        blocked=np.ascontiguousarray(blocked_top_down[::-1]),
        unknown=np.ascontiguousarray(unknown_top_down[::-1]) if unknown_top_down.any() else None, lidar_outside=outside,
    )


def _map_name(path: Path) -> str:
    """The name ``load_map`` accepts for a shipped map (``generated/loop``), else the file stem."""
    try:
        return str(path.resolve().relative_to(MAPS_DIR).with_suffix(""))
    except ValueError:
        return path.stem


def save_map(path: Path, blocked: np.ndarray, resolution: float, origin: tuple[float, float, float]) -> Path:
    """Write ``blocked`` (row 0 at the bottom) as a map_server YAML + PNG pair; returns the YAML path."""
    path = Path(path)
    image = np.where(blocked[::-1], 0, 254).astype(np.uint8)
    png = path.with_suffix(".png")
    Image.fromarray(image, mode="L").save(png)
    path.with_suffix(".yaml").write_text(
        yaml.safe_dump({
            "image": png.name, "resolution": float(resolution), "origin": [float(v) for v in origin],
            "negate": 0, "occupied_thresh": 0.65, "free_thresh": 0.196,
        }, sort_keys=False)
    )
    return path.with_suffix(".yaml")
