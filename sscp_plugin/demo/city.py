"""Procedural street scenes for the synthetic demo dataset.

:class:`StreetWorld` is a semantic world on the lattice of the SSC grid (a
raw id and an object id per solid cell, a ground heightfield per column);
:func:`build_street` lays out one street per sequence (road, buildings,
vegetation, street furniture, parked vehicles, movers) and the ego
trajectory through it in whole cells, so every frame's SSC volume is an
exact crop of the world. What a street holds:
docs/demo_recipe.md#the-demo-data.
"""
import math
from dataclasses import dataclass, field
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from ..core.grid import VoxelGrid
from ..core.label_map import SEMANTIC_KITTI

__all__ = [
    'RAW', 'StreetWorld', 'Mover', 'Street', 'build_street', 'THING_RAW_IDS'
]

#: Raw id of every SemanticKITTI class name (``RAW['moving-car'] == 252``).
RAW: Dict[str, int] = {
    name: raw
    for raw, name in SEMANTIC_KITTI.raw_labels.items()
}

#: Raw ids whose points carry an instance id in ``labels/*.label``.
THING_RAW_IDS = frozenset(
    RAW[n]
    for n in ('car', 'bicycle', 'bus', 'motorcycle', 'truck', 'other-vehicle',
              'person', 'bicyclist', 'motorcyclist', 'moving-car',
              'moving-bicyclist', 'moving-person', 'moving-motorcyclist',
              'moving-bus', 'moving-truck', 'moving-other-vehicle'))

#: A shape: boxes ``(i0, i1, j0, j1, k0, k1, raw)`` in cells relative to an
#: anchor (x, y along the footprint; k above the base layer).
Shape = List[Tuple[int, int, int, int, int, int, int]]


@dataclass
class Mover:
    """An object that moves along a straight line, in whole cells.

    Args:
        shape: Boxes relative to the anchor cell.
        instance: Object id.
        anchor: World cell ``(i, j, k)`` of the anchor at frame 0.
        velocity: Cells per frame along x and y.
    """

    shape: Shape
    instance: int
    anchor: Tuple[int, int, int]
    velocity: Tuple[float, float]

    def anchor_at(self, frame: int) -> Tuple[int, int, int]:
        """World cell of the anchor at ``frame``."""
        return (self.anchor[0] + int(round(self.velocity[0] * frame)),
                self.anchor[1] + int(round(self.velocity[1] * frame)),
                self.anchor[2])


class StreetWorld:
    """Semantic world on the SSC lattice.

    Args:
        x_range: Metric extent along x (rounded outwards to whole cells).
        y_range: Metric extent along y.
        grid: SSC grid; its voxel size and z layers are the world's.

    Attributes:
        labels: (X, Y, Z) uint16 raw id of solid cells (0 = air).
        instance: (X, Y, Z) uint16 object id of solid cells (0 = none).
        ground_height: (X, Y) float32 ground surface height (world z).
        ground_raw: (X, Y) uint16 raw id of the ground of each column.
        movers: Objects stamped per frame (see :meth:`stamp_movers`).
    """

    def __init__(self, x_range: Tuple[float, float],
                 y_range: Tuple[float, float], grid: VoxelGrid) -> None:
        v = float(grid.voxel_size)
        i0, i1 = math.floor(x_range[0] / v), math.ceil(x_range[1] / v)
        j0, j1 = math.floor(y_range[0] / v), math.ceil(y_range[1] / v)
        self.voxel_size = v
        self.min_bound = (i0 * v, j0 * v, float(grid.min_bound[2]))
        self.shape = (i1 - i0, j1 - j0, int(grid.dims[2]))
        self.labels = np.zeros(self.shape, dtype=np.uint16)
        self.instance = np.zeros(self.shape, dtype=np.uint16)
        self.ground_height = np.full(
            self.shape[:2], self.min_bound[2] + 0.3, dtype=np.float32)
        self.ground_raw = np.full(
            self.shape[:2], RAW['terrain'], dtype=np.uint16)
        self.movers: List[Mover] = []
        self._next_instance = 1

    # ------------------------------------------------------------------ #
    # coordinates
    def ci(self, x: float) -> int:
        """Cell index along x of a metric x."""
        return int(
            math.floor((x - self.min_bound[0]) / self.voxel_size + 1e-6))

    def cj(self, y: float) -> int:
        """Cell index along y of a metric y."""
        return int(
            math.floor((y - self.min_bound[1]) / self.voxel_size + 1e-6))

    def layer(self, z: float) -> int:
        """Layer (cell index along z) containing height ``z``."""
        return int(
            math.floor((z - self.min_bound[2]) / self.voxel_size + 1e-6))

    def span(self, a: float, b: float, axis: int) -> Tuple[int, int]:
        """Cell range ``[lo, hi)`` covering ``[a, b)`` (at least one cell)."""
        lo_m, hi_m = min(a, b), max(a, b)
        lo = int(round((lo_m - self.min_bound[axis]) / self.voxel_size))
        hi = int(round((hi_m - self.min_bound[axis]) / self.voxel_size))
        return lo, max(hi, lo + 1)

    def lattice_point(self, cell: Sequence[int]) -> np.ndarray:
        """Metric position of a sensor at world cell ``(i, j)`` and z = 0.

        Only ``cell[0]`` and ``cell[1]`` are used; the sensor height is the
        world's z = 0 (the grid's z layers are the world's).
        """
        return np.array([
            self.min_bound[0] + cell[0] * self.voxel_size,
            self.min_bound[1] + cell[1] * self.voxel_size, 0.0
        ])

    def new_instance(self) -> int:
        """A fresh object id (1..65535)."""
        inst = self._next_instance
        if inst > 65535:
            raise RuntimeError('more than 65535 objects in one street')
        self._next_instance += 1
        return inst

    def ground_z(self, x: float, y: float) -> float:
        """Ground surface height under ``(x, y)`` (clamped to the world)."""
        i = min(max(self.ci(x), 0), self.shape[0] - 1)
        j = min(max(self.cj(y), 0), self.shape[1] - 1)
        return float(self.ground_height[i, j])

    def base_layer(self, x: float, y: float) -> int:
        """Layer of the ground surface under ``(x, y)``."""
        return self.layer(self.ground_z(x, y))

    # ------------------------------------------------------------------ #
    # ground
    def set_ground(self, x0: float, x1: float, y0: float, y1: float, height,
                   name: str) -> None:
        """Set the ground height (scalar or callable) and class of a box."""
        si, sj = self._slices(x0, x1, y0, y1)
        if si is None:
            return
        if callable(height):
            height = height(si, sj)
        self.ground_height[si, sj] = height
        self.ground_raw[si, sj] = RAW[name]

    def _slices(self, x0, x1, y0, y1):
        i0, i1 = self.span(x0, x1, 0)
        j0, j1 = self.span(y0, y1, 1)
        i0, i1 = max(i0, 0), min(i1, self.shape[0])
        j0, j1 = max(j0, 0), min(j1, self.shape[1])
        if i0 >= i1 or j0 >= j1:
            return None, None
        return slice(i0, i1), slice(j0, j1)

    # ------------------------------------------------------------------ #
    # solids
    def fill_cells(self,
                   i0: int,
                   i1: int,
                   j0: int,
                   j1: int,
                   k0: int,
                   k1: int,
                   raw: int,
                   inst: int,
                   only_air: bool = True,
                   mask: Optional[np.ndarray] = None):
        """Fill a cell box (clipped to the world); returns an undo record."""
        a0, a1 = max(i0, 0), min(i1, self.shape[0])
        b0, b1 = max(j0, 0), min(j1, self.shape[1])
        c0, c1 = max(k0, 0), min(k1, self.shape[2])
        if a0 >= a1 or b0 >= b1 or c0 >= c1:
            return None
        sl = (slice(a0, a1), slice(b0, b1), slice(c0, c1))
        sub = self.labels[sl]
        sel = (sub == 0) if only_air else np.ones(sub.shape, dtype=bool)
        if mask is not None:
            sel &= mask[a0 - i0:a1 - i0, b0 - j0:b1 - j0, c0 - k0:c1 - k0]
        sub[sel] = raw
        self.instance[sl][sel] = inst
        return sl, sel

    def carve(self, i0: int, i1: int, j0: int, j1: int, k0: int,
              k1: int) -> None:
        """Turn a cell box into air (window and door recesses)."""
        self.fill_cells(i0, i1, j0, j1, k0, k1, 0, 0, only_air=False)

    def box(self,
            x0: float,
            x1: float,
            y0: float,
            y1: float,
            h0: float,
            h1: float,
            name: str,
            inst: Optional[int] = None,
            base: Optional[int] = None,
            only_air: bool = True) -> int:
        """Solid box from ``h0`` to ``h1`` metres above the local ground.

        Returns:
            int: The object id used.
        """
        inst = self.new_instance() if inst is None else inst
        i0, i1 = self.span(x0, x1, 0)
        j0, j1 = self.span(y0, y1, 1)
        if base is None:
            base = self.base_layer(0.5 * (x0 + x1), 0.5 * (y0 + y1))
        k0 = base + int(round(h0 / self.voxel_size))
        k1 = max(base + int(round(h1 / self.voxel_size)), k0 + 1)
        self.fill_cells(i0, i1, j0, j1, k0, k1, RAW[name], inst, only_air)
        return inst

    def blob(self, cx: float, cy: float, cz: float, rx: float, ry: float,
             rz: float, name: str, inst: int) -> None:
        """Solid ellipsoid (absolute world z), into air cells only."""
        i0, i1 = self.span(cx - rx, cx + rx, 0)
        j0, j1 = self.span(cy - ry, cy + ry, 1)
        k0, k1 = self.layer(cz - rz), self.layer(cz + rz) + 1
        v = self.voxel_size
        x = self.min_bound[0] + (np.arange(i0, i1) + 0.5) * v
        y = self.min_bound[1] + (np.arange(j0, j1) + 0.5) * v
        z = self.min_bound[2] + (np.arange(k0, k1) + 0.5) * v
        d = (((x - cx) / rx) ** 2)[:, None, None] + \
            (((y - cy) / ry) ** 2)[None, :, None] + \
            (((z - cz) / rz) ** 2)[None, None, :]
        self.fill_cells(
            i0, i1, j0, j1, k0, k1, RAW[name], inst, True, mask=d <= 1.0)

    def stamp(self,
              shape: Shape,
              anchor: Sequence[int],
              inst: int,
              only_air: bool = True) -> list:
        """Stamp a shape at ``anchor``; returns undo records."""
        undo = []
        for (i0, i1, j0, j1, k0, k1, raw) in shape:
            rec = self.fill_cells(anchor[0] + i0, anchor[0] + i1,
                                  anchor[1] + j0, anchor[1] + j1,
                                  anchor[2] + k0, anchor[2] + k1, raw, inst,
                                  only_air)
            if rec is not None:
                undo.append(rec)
        return undo

    def unstamp(self, undo: list) -> None:
        """Revert :meth:`stamp` records (in reverse order)."""
        for sl, sel in reversed(undo):
            self.labels[sl][sel] = 0
            self.instance[sl][sel] = 0

    def stamp_movers(self, frame: int) -> list:
        """Stamp every mover at its position of ``frame``."""
        undo = []
        for m in self.movers:
            undo += self.stamp(m.shape, m.anchor_at(frame), m.instance)
        return undo

    # ------------------------------------------------------------------ #
    # SSC crops
    def ssc_offset(self, ego_cell: Sequence[int],
                   grid: VoxelGrid) -> Tuple[int, int, int]:
        """World cell of voxel ``[0, 0, 0]`` of a frame's SSC volume."""
        v = self.voxel_size
        mx = round(grid.min_bound[0] / v)
        my = round(grid.min_bound[1] / v)
        return (int(ego_cell[0] + mx), int(ego_cell[1] + my), 0)

    def _crop_slices(self, ego_cell, grid):
        o = self.ssc_offset(ego_cell, grid)
        dims = grid.dims
        if (o[0] < 0 or o[1] < 0 or o[0] + dims[0] > self.shape[0]
                or o[1] + dims[1] > self.shape[1]):
            raise ValueError(f'SSC volume at world cell {tuple(ego_cell)} '
                             f'leaves the world of shape {self.shape}')
        return slice(o[0], o[0] + dims[0]), slice(o[1], o[1] + dims[1])

    def crop_mask(self, mask: np.ndarray, ego_cell: Sequence[int],
                  grid: VoxelGrid) -> np.ndarray:
        """Crop an (X, Y, Z) world mask to a frame's SSC volume."""
        si, sj = self._crop_slices(ego_cell, grid)
        return np.ascontiguousarray(mask[si, sj, :])

    def crop_labels(self, ego_cell: Sequence[int],
                    grid: VoxelGrid) -> np.ndarray:
        """Raw-id ground truth ``[x, y, z]`` (uint16) of a frame's volume.

        A voxel holds the raw id of its solid cell, else the ground class of
        its column if the ground surface lies above the voxel's bottom, else
        0 (empty) — the same rule the ray caster uses, so every return's
        voxel carries the return's class.
        """
        si, sj = self._crop_slices(ego_cell, grid)
        obj = self.labels[si, sj, :]
        zb = self.min_bound[2] + np.arange(self.shape[2]) * self.voxel_size
        gmask = zb[None, None, :] < self.ground_height[si, sj, None]
        ground = np.where(gmask, self.ground_raw[si, sj, None],
                          np.uint16(0)).astype(np.uint16)
        return np.where(obj != 0, obj, ground).astype(np.uint16)


# --------------------------------------------------------------------------- #
# object shapes (cells)
def _c(m: float, v: float) -> int:
    return max(1, int(round(m / v)))


def car_shape(rng: np.random.Generator, v: float, raw: int) -> Shape:
    """Car: lower body and a narrower cabin (3.9-4.8 x 1.7-1.9 x 1.4-1.6 m)."""
    L, W = _c(rng.uniform(3.9, 4.8), v), _c(rng.uniform(1.7, 1.9), v)
    H, hb = _c(rng.uniform(1.4, 1.6), v), _c(0.9, v)
    return [(0, L, 0, W, 0, hb, raw),
            (int(0.22 * L), int(0.8 * L), 1, W - 1, hb, H, raw)]


def van_shape(rng: np.random.Generator, v: float, raw: int) -> Shape:
    """Van / other-vehicle: 4.8-5.6 x 1.9-2.1 x 1.9-2.4 m."""
    L, W = _c(rng.uniform(4.8, 5.6), v), _c(rng.uniform(1.9, 2.1), v)
    H = _c(rng.uniform(1.9, 2.4), v)
    return [(0, L, 0, W, 0, _c(1.0, v), raw),
            (int(0.18 * L), L, 0, W, _c(1.0, v), H, raw)]


def truck_shape(rng: np.random.Generator, v: float, raw: int) -> Shape:
    """Truck: cab and a raised box (7-9.5 x 2.5 x 3.2-3.6 m)."""
    L, W = _c(rng.uniform(7.0, 9.5), v), _c(2.5, v)
    cab = _c(2.2, v)
    return [(0, cab, 0, W, 0, _c(2.8, v), raw),
            (cab + 1, L, 0, W, _c(0.6, v), _c(rng.uniform(3.2, 3.6), v), raw)]


def bus_shape(rng: np.random.Generator, v: float, raw: int) -> Shape:
    """Bus: 10-12 x 2.5 x 3.0-3.2 m box with 0.2 m clearance."""
    L, W = _c(rng.uniform(10.0, 12.0), v), _c(2.5, v)
    return [(0, L, 0, W, 1, _c(rng.uniform(3.0, 3.2), v), raw)]


def motorcycle_shape(rng: np.random.Generator, v: float, raw: int) -> Shape:
    """Motorcycle: 2.0 x 0.4 x 1.2 m."""
    L = _c(rng.uniform(1.9, 2.2), v)
    return [(0, L, 0, 2, 0, _c(0.8, v), raw),
            (int(0.25 * L), int(0.75 * L), 0, 2, _c(0.8, v), _c(1.2, v), raw)]


def bicycle_shape(rng: np.random.Generator, v: float, raw: int) -> Shape:
    """Bicycle: two wheels, frame, saddle and handlebar (1.8 x 0.2 x 1.1 m)."""
    L, wh = _c(1.8, v), _c(0.6, v)
    return [(0, wh, 0, 1, 0, wh, raw), (L - wh, L, 0, 1, 0, wh, raw),
            (wh - 1, L - wh + 1, 0, 1, wh - 1, wh + 1, raw),
            (1, 2, 0, 1, wh, _c(1.0, v), raw),
            (L - 2, L - 1, 0, 1, wh, _c(1.1, v), raw)]


def person_shape(rng: np.random.Generator, v: float, raw: int) -> Shape:
    """Pedestrian: legs, wider torso and head (0.4-0.6 x 0.6 x 1.6-1.9 m)."""
    H = _c(rng.uniform(1.6, 1.9), v)
    legs = _c(0.85, v)
    return [(0, 2, 0, 2, 0, legs, raw), (0, 2, -1, 3, legs, H - 1, raw),
            (0, 2, 0, 2, H - 1, H, raw)]


def rider_shape(rng: np.random.Generator,
                v: float,
                raw: int,
                motor: bool = False) -> Shape:
    """Bicyclist / motorcyclist: the two-wheeler plus rider, all ``raw``."""
    base = (motorcycle_shape if motor else bicycle_shape)(rng, v, raw)
    L = max(b[1] for b in base)
    return base + [(int(0.3 * L), int(0.65 * L), -1, 2, _c(
        0.9, v), _c(rng.uniform(1.6, 1.8), v), raw)]


def _shape_dims(shape: Shape) -> Tuple[int, int]:
    return max(b[1] for b in shape), max(b[3] for b in shape)


# --------------------------------------------------------------------------- #
@dataclass
class Street:
    """A generated street and the ego trajectory through it.

    Attributes:
        world: The semantic world.
        ego_cells: (F, 2) int world cells of the sensor per frame.
        layout: The street's cross-section parameters (for the record).
    """

    world: StreetWorld
    ego_cells: np.ndarray
    layout: Dict = field(default_factory=dict)


def _intervals_overlap(a0, a1, intervals, margin=0.0):
    return any(a0 < b1 + margin and a1 > b0 - margin for b0, b1 in intervals)


def build_street(rng: np.random.Generator,
                 grid: VoxelGrid,
                 n_frames: int,
                 *,
                 x_start: float = 0.0,
                 max_range: float = 80.0,
                 sensor_height: float = 1.73) -> Street:
    """Lay out one procedural street and an ego trajectory through it.

    Args:
        rng: Random generator (all randomness of the street).
        grid: SSC grid (lattice and volume size).
        n_frames: Number of frames of the sequence (the trajectory length
            follows from the drawn speed, 0.8-1.2 m per frame).
        x_start: Ego x (metres) at frame 0.
        max_range: Lidar range; the world extends this far around the path.
        sensor_height: Height of the sensor above the road surface.

    Returns:
        Street: The world (static objects drawn, movers listed) and the ego
        cells of every frame.

    Examples:
        >>> from sscp_plugin.core.grid import SEMANTIC_KITTI_GRID as G
        >>> street = build_street(np.random.default_rng(0), G,
        ...                       n_frames=5)  # doctest: +SKIP
        >>> gt = street.world.crop_labels(street.ego_cells[0],
        ...                               G)  # doctest: +SKIP
        >>> gt.shape  # doctest: +SKIP
        (256, 256, 32)
    """
    v = float(grid.voxel_size)
    for ax in (0, 1):
        q = grid.min_bound[ax] / v
        if abs(q - round(q)) > 1e-6:
            raise ValueError(f'the demo needs grid.min_bound[{ax}] to be a '
                             f'multiple of voxel_size, got {grid.min_bound}')
    # ---- ego trajectory (whole cells per frame) -------------------------- #
    speed_cells = max(1, int(round(rng.choice([0.8, 1.0, 1.2]) / v)))
    speed = speed_cells * v
    traj_len = speed * max(n_frames - 1, 0)
    ext = grid.dims[0] * v + grid.min_bound[0]  # SSC reach ahead
    pad = max(max_range, ext)
    half_y = max(2.0 * abs(grid.min_bound[1]), 30.0)
    world = StreetWorld((x_start - pad, x_start + traj_len + pad),
                        (-half_y, half_y), grid)
    x_lo = world.min_bound[0]
    x_hi = world.min_bound[0] + world.shape[0] * v
    y_edge = world.min_bound[1] + world.shape[1] * v  # = +half_y (rounded)

    # ---- cross-section --------------------------------------------------- #
    road_z = -float(sensor_height)
    lane_w = rng.uniform(3.2, 3.6)
    n_lanes = int(rng.choice([2, 4], p=[0.6, 0.4]))
    median = rng.uniform(1.2, 2.4) if (n_lanes == 4 and rng.random() < 0.5) \
        else 0.0
    road_half = n_lanes * lane_w / 2 + median / 2
    curb = rng.uniform(0.12, 0.16)
    side_z = road_z + curb
    park_w = {
        -1: 2.4 if rng.random() < 0.75 else 0.0,
        +1: 2.4 if rng.random() < 0.55 else 0.0
    }
    side_w = {s: rng.uniform(2.0, 4.0) for s in (-1, 1)}
    r1 = {s: road_half + park_w[s] for s in (-1, 1)}  # curb line |y|
    r2 = {s: r1[s] + side_w[s] for s in (-1, 1)}  # sidewalk edge
    avenue = {s: rng.random() < 0.75 for s in (-1, 1)}
    bh_lo = rng.uniform(5.0, 9.0)
    bh_hi = bh_lo + rng.uniform(4.0, 14.0)

    # terrain: slightly raised, gently undulating
    ph = rng.uniform(0, 2 * np.pi, 4)
    lam = rng.uniform(6.0, 20.0, 4)
    xs = world.min_bound[0] + (np.arange(world.shape[0]) + 0.5) * v
    ys = world.min_bound[1] + (np.arange(world.shape[1]) + 0.5) * v
    und = (0.03 * np.sin(2 * np.pi * xs / lam[0] + ph[0])[:, None] *
           np.sin(2 * np.pi * ys / lam[1] + ph[1])[None, :] +
           0.03 * np.sin(2 * np.pi *
                         (xs[:, None] + ys[None, :]) / lam[2] + ph[2]))
    world.ground_height[:] = (road_z + curb + 0.05 + und).astype(np.float32)
    world.ground_raw[:] = RAW['terrain']

    def sy(s, a, b):
        """Metric y interval on side ``s`` between |y| = a and |y| = b."""
        return (a, b) if s > 0 else (-b, -a)

    # road, median, parking, sidewalks
    world.set_ground(x_lo, x_hi, -road_half, road_half, road_z, 'road')
    median_kind = None
    if median > 0:
        median_kind = 'terrain' if rng.random() < 0.5 else 'other-ground'
        world.set_ground(x_lo, x_hi, -median / 2, median / 2, side_z,
                         median_kind)
    for s in (-1, 1):
        if park_w[s] > 0:
            world.set_ground(x_lo, x_hi, *sy(s, road_half, r1[s]), road_z,
                             'parking')
        world.set_ground(x_lo, x_hi, *sy(s, r1[s], r2[s]), side_z, 'sidewalk')

    # cross streets
    cross: List[Tuple[float, float]] = []
    x = x_lo + rng.uniform(20.0, 70.0)
    while x < x_hi - 15.0:
        w = rng.uniform(8.0, 12.0)
        cross.append((x, x + w))
        x += w + rng.uniform(60.0, 120.0)
    cross_sw = rng.uniform(2.0, 3.5)
    for (c0, c1) in cross:
        for s in (-1, 1):
            world.set_ground(c0 - cross_sw, c0, *sy(s, r1[s], y_edge), side_z,
                             'sidewalk')
            world.set_ground(c1, c1 + cross_sw, *sy(s, r1[s], y_edge), side_z,
                             'sidewalk')
            world.set_ground(c0, c1, *sy(s, road_half - 0.01, y_edge), road_z,
                             'road')
    blocked = [(c0 - cross_sw, c1 + cross_sw) for c0, c1 in cross]

    ego_y = -(median / 2 + (n_lanes / 2 - 0.5) * lane_w)
    ego_j = world.cj(ego_y + 1e-9)
    ego_i0 = world.ci(x_start + 1e-9)
    ego_cells = np.stack(
        [ego_i0 + speed_cells * np.arange(n_frames),
         np.full(n_frames, ego_j)],
        axis=1).astype(np.int64)
    x_ego0 = world.lattice_point(ego_cells[0])[0]
    show_lo, show_hi = x_ego0 + 5.0, x_ego0 + 0.85 * ext

    def stepped(step_lo, step_hi, first=None):
        """Positions over the street with random steps, one in the showcase
        window ahead of the ego start (so short sequences see everything)."""
        a = rng.uniform(show_lo, show_hi) if first is None else first
        out = [a]
        x = a - rng.uniform(step_lo, step_hi)
        while x > x_lo + 1:
            out.append(x)
            x -= rng.uniform(step_lo, step_hi)
        x = a + rng.uniform(step_lo, step_hi)
        while x < x_hi - 1:
            out.append(x)
            x += rng.uniform(step_lo, step_hi)
        return sorted(out)

    def place_shape(shape, xc, yc, inst=None, raw_base=None):
        L, W = _shape_dims(shape)
        inst = world.new_instance() if inst is None else inst
        base = world.base_layer(xc, yc) if raw_base is None else raw_base
        anchor = (world.ci(xc) - L // 2, world.cj(yc) - W // 2, base)
        world.stamp(shape, anchor, inst)
        return inst

    # ---- buildings and frontages ------------------------------------------ #
    def tree(xc, yc, crown_scale=1.0):
        inst = world.new_instance()
        tw = v if rng.random() < 0.6 else 2 * v
        th = rng.uniform(2.0, 3.5)
        world.box(xc, xc + tw, yc, yc + tw, 0.0, th, 'trunk', inst)
        gz = world.ground_z(xc, yc)
        crown = world.new_instance()
        r = rng.uniform(1.3, 2.8) * crown_scale
        for _ in range(int(rng.integers(2, 5))):
            world.blob(xc + rng.normal(0, 0.4 * r),
                       yc + rng.normal(0, 0.4 * r),
                       gz + th + rng.uniform(0.4, 1.0) * r,
                       r * rng.uniform(0.7, 1.1), r * rng.uniform(0.7, 1.1),
                       r * rng.uniform(0.5, 0.9), 'vegetation', crown)

    def bush(xc, yc):
        gz = world.ground_z(xc, yc)
        r = rng.uniform(0.5, 1.3)
        world.blob(xc, yc, gz + 0.4 * r, r * rng.uniform(0.8, 1.5), r,
                   r * rng.uniform(0.6, 1.0), 'vegetation',
                   world.new_instance())

    def facade(x0, x1, s, y_face, base, height):
        """Window and door recesses (one cell deep) on the street face."""
        # the first solid row of cells seen from the street
        jf = world.cj(y_face + 0.5 * v * s)
        floor_h = rng.uniform(2.8, 3.4)
        win_w, win_h = rng.uniform(1.0, 1.6), rng.uniform(1.2, 1.6)
        pitch = rng.uniform(2.4, 3.6)
        shop = rng.random() < 0.4
        z = 0.0
        f = 0
        while z + floor_h <= height + 1e-6:
            if f == 0 and shop:
                xw = x0 + 1.0
                while xw + 2.5 < x1 - 0.5:
                    i0, i1 = world.span(xw, xw + 2.5, 0)
                    world.carve(i0, i1, jf, jf + 1, base + _c(0.6, v),
                                base + _c(2.6, v))
                    xw += rng.uniform(3.0, 4.5)
            elif f == 0:
                xd = rng.uniform(x0 + 1.0, max(x0 + 1.1, x1 - 2.0))
                i0, i1 = world.span(xd, xd + 1.0, 0)
                world.carve(i0, i1, jf, jf + 1, base, base + _c(2.2, v))
            else:
                xw = x0 + rng.uniform(0.6, 1.2)
                while xw + win_w < x1 - 0.4:
                    i0, i1 = world.span(xw, xw + win_w, 0)
                    k0 = base + _c(z + 0.9, v)
                    world.carve(i0, i1, jf, jf + 1, k0, k0 + _c(win_h, v))
                    xw += pitch
            z += floor_h
            f += 1

    def building(x0, x1, s, setback, depth=None):
        depth = rng.uniform(8.0, 16.0) if depth is None else depth
        h = rng.uniform(bh_lo, bh_hi)
        yf = r2[s] + setback
        ya, yb = sy(s, yf, yf + depth)
        base = world.base_layer(0.5 * (x0 + x1), s * (yf + 0.5))
        # the building reaches down to its foundation
        world.set_ground(x0, x1, ya, yb, side_z + 0.02, 'building')
        world.box(x0, x1, ya, yb, 0.0, h, 'building', base=base)
        facade(x0, x1, s, s * yf, base, h)

    def fence_line(x0, x1, s, yabs, name='fence', h=None):
        h = rng.uniform(1.0, 1.8) if h is None else h
        ya, yb = sy(s, yabs, yabs + v)
        inst = world.new_instance()
        gate = rng.uniform(x0, x1) if rng.random() < 0.5 else None
        xa = x0
        for xb in ([gate, x1] if gate is not None else [x1]):
            if xb - xa > 0.2:
                world.box(xa, xb, ya, yb, 0.0, h, name, inst)
            xa = xb + 1.2

    def frontage(x0, x1, s, kind, setback):
        y0, y1 = r2[s], r2[s] + setback
        if kind == 'lawn':
            if rng.random() < 0.7:
                fence_line(x0, x1, s, y0)
            for _ in range(int((x1 - x0) / 2.5) + 1):
                yb = rng.uniform(y0 + 0.8, max(y0 + 0.9, y1 - 0.8))
                bush(rng.uniform(x0, x1), s * yb)
            if setback > 4 and rng.random() < 0.6:
                tree(
                    rng.uniform(x0 + 1, max(x0 + 1.1, x1 - 1)),
                    s * 0.5 * (y0 + y1))
        elif kind == 'paved':
            world.set_ground(x0, x1, *sy(s, y0, y1), side_z + 0.02,
                             'other-ground')
            for _ in range(int(rng.integers(0, 3))):
                xb = rng.uniform(x0, x1)
                world.box(xb, xb + 0.6, *sy(s, y1 - 0.8, y1 - 0.2), 0.0, 1.0,
                          'other-object')
            if rng.random() < 0.6:
                place_shape(
                    bicycle_shape(rng, v, RAW['bicycle']),
                    rng.uniform(x0 + 1, max(x0 + 1.1, x1 - 1)), s * (y1 - 1.2))
        elif kind == 'hedge':
            inst = world.new_instance()
            hh = rng.uniform(0.8, 1.6)
            world.box(x0, x1, *sy(s, y0 + 0.2, y0 + rng.uniform(0.6, 1.0)),
                      0.0, hh, 'vegetation', inst)
        elif kind == 'wall':
            fence_line(x0, x1, s, y0, 'other-structure', rng.uniform(0.6, 1.2))

    for s in (-1, 1):
        x = x_lo
        while x < x_hi:
            nxt = [b for b in blocked if b[1] > x]
            if nxt and nxt[0][0] <= x:
                x = nxt[0][1] + 0.5
                continue
            limit = min(nxt[0][0] - 0.5 if nxt else x_hi, x_hi)
            L = rng.uniform(8.0, 30.0)
            if limit - x < 6.0:
                x = limit + 0.5
                continue
            x1 = min(x + L, limit)
            kind = rng.choice(['none', 'lawn', 'paved', 'hedge', 'wall'],
                              p=[0.2, 0.4, 0.12, 0.2, 0.08])
            setback = 0.0 if kind == 'none' else rng.uniform(2.0, 8.0)
            building(x, x1, s, setback)
            if kind != 'none':
                frontage(x, x1, s, kind, setback)
            x = x1
            if rng.random() < 0.5:
                g = rng.uniform(3.0, 10.0)
                g1 = min(x + g, limit)
                gk = rng.choice(['garden', 'driveway', 'fence'],
                                p=[0.5, 0.25, 0.25])
                if gk == 'garden':
                    tree(0.5 * (x + g1), s * (r2[s] + rng.uniform(2.0, 5.0)))
                    for _ in range(int(rng.integers(1, 4))):
                        bush(
                            rng.uniform(x, g1),
                            s * (r2[s] + rng.uniform(1.0, 8.0)))
                elif gk == 'driveway':
                    world.set_ground(x + 0.4, g1 - 0.4, *sy(s, r2[s], y_edge),
                                     side_z + 0.01, 'other-ground')
                else:
                    fence_line(x, g1, s, r2[s] + 0.2)
                x = g1
        # back row closing the view far off the street
        x = x_lo
        yb0 = min(r2[s] + 26.0, y_edge - 4.0)
        while x < x_hi:
            L = rng.uniform(10.0, 40.0)
            x1 = min(x + L, x_hi)
            if not _intervals_overlap(x, x1, blocked):
                h = rng.uniform(bh_lo, bh_hi + 6.0)
                world.box(x, x1, *sy(s, yb0 + rng.uniform(0, 3), y_edge), 0.0,
                          h, 'building')
            x = x1 + rng.uniform(0.0, 4.0)

    # ---- sidewalk furniture ---------------------------------------------- #
    def on_sidewalk(xc):
        return not _intervals_overlap(xc - 0.5, xc + 0.5, blocked)

    for s in (-1, 1):
        for xc in stepped(22.0, 35.0):  # street lights
            if on_sidewalk(xc):
                inst = world.box(xc, xc + v,
                                 *sy(s, r1[s] + 0.4, r1[s] + 0.4 + v), 0.0,
                                 rng.uniform(6.0, 8.0), 'pole')
                top = world.base_layer(xc, s * (r1[s] + 0.5)) + _c(6.0, v)
                ja, jb = world.span(*sy(s, r1[s] - 1.5, r1[s] + 0.4), 1)
                ia, ib = world.span(xc, xc + v, 0)
                world.fill_cells(ia, ib, ja, jb, top - 1, top, RAW['pole'],
                                 inst)
        if avenue[s] and side_w[s] >= 2.4:
            for xc in stepped(6.0, 12.0):
                if on_sidewalk(xc):
                    tree(xc, s * (r1[s] + min(1.2, 0.5 * side_w[s])))
        signs = stepped(25.0, 60.0)
        signs += [c0 - 1.0 for c0, _ in cross] + [c1 + 1.0 for _, c1 in cross]
        for xc in signs:
            yv = s * (r1[s] + 0.3)
            world.box(xc, xc + v, yv, yv + v, 0.0, rng.uniform(2.4, 3.2),
                      'pole')
            pw, ph_ = rng.uniform(0.6, 0.9), rng.uniform(0.6, 0.8)
            top = world.base_layer(xc, yv) + _c(2.4, v)
            ia, ib = world.span(xc - v, xc, 0)
            ja, jb = world.span(yv - pw / 2, yv + pw / 2, 1)
            world.fill_cells(ia, ib, ja, jb, top - _c(ph_, v), top,
                             RAW['traffic-sign'], world.new_instance())
        for xc in stepped(15.0, 40.0):  # bins and benches
            if on_sidewalk(xc):
                if rng.random() < 0.6:
                    world.box(xc, xc + 0.6, *sy(s, r2[s] - 0.8, r2[s] - 0.2),
                              0.0, 1.0, 'other-object')
                else:
                    world.box(xc, xc + 1.6, *sy(s, r2[s] - 0.8, r2[s] - 0.2),
                              0.0, 0.5, 'other-object')
        if rng.random() < 0.6:  # bus shelter
            xc = rng.uniform(x_lo + 10, x_hi - 10)
            if on_sidewalk(xc) and on_sidewalk(xc + 3):
                inst = world.new_instance()
                ya, yb = sy(s, r2[s] - 1.6, r2[s] - 0.2)
                world.box(xc, xc + 3.0, *sy(s, r2[s] - 0.4, r2[s] - 0.2), 0.0,
                          2.4, 'other-structure', inst)
                world.box(xc, xc + v, ya, yb, 0.0, 2.4, 'other-structure',
                          inst)
                world.box(xc + 3.0 - v, xc + 3.0, ya, yb, 0.0, 2.4,
                          'other-structure', inst)
                world.box(xc, xc + 3.0, ya, yb, 2.2, 2.4, 'other-structure',
                          inst)
        for xc in stepped(15.0, 40.0):  # parked bicycles
            if on_sidewalk(xc):
                place_shape(
                    bicycle_shape(rng, v, RAW['bicycle']), xc,
                    s * (r2[s] - rng.uniform(0.4, 1.0)))
        for xc in stepped(12.0, 35.0):  # standing persons
            if on_sidewalk(xc):
                place_shape(
                    person_shape(rng, v, RAW['person']), xc,
                    s * (r1[s] + rng.uniform(0.8, side_w[s] - 0.6)))
        for xc in stepped(20.0, 45.0):  # walking persons
            shape = person_shape(rng, v, RAW['moving-person'])
            yc = s * (r1[s] + rng.uniform(0.8, side_w[s] - 0.6))
            vel = rng.choice([-1, 1]) * rng.uniform(0.1, 0.16) / v
            world.movers.append(
                Mover(shape, world.new_instance(),
                      (world.ci(xc), world.cj(yc), world.base_layer(xc, yc)),
                      (vel, 0.0)))

    # ---- parked vehicles ------------------------------------------------- #
    def parked_kind():
        return rng.choice(['car', 'van', 'truck', 'motorcycle'],
                          p=[0.84, 0.07, 0.03, 0.06])

    builders = dict(
        car=(car_shape, 'car'),
        van=(van_shape, 'other-vehicle'),
        truck=(truck_shape, 'truck'),
        motorcycle=(motorcycle_shape, 'motorcycle'))
    for s in (-1, 1):
        if park_w[s] <= 0:
            continue
        # showcase: one van or truck in the window ahead of the ego start
        special = rng.uniform(show_lo, show_hi)
        x = x_lo + rng.uniform(0, 5)
        while x < x_hi - 5:
            if _intervals_overlap(x, x + 6, blocked, margin=4.0):
                x += 3.0
                continue
            if rng.random() < 0.3:
                x += rng.uniform(5.0, 15.0)
                continue
            kind = parked_kind()
            if special is not None and x >= special:
                # a van on the ego side, a truck across the street
                kind, special = ('van' if s < 0 else 'truck'), None
            fn, name = builders[kind]
            shape = fn(rng, v, RAW[name])
            L, W = _shape_dims(shape)
            if _intervals_overlap(x, x + L * v, blocked, margin=4.0):
                x += 3.0
                continue
            # parked against the curb
            yc = s * (
                road_half + max(0.5 * W * v, park_w[s] - 0.5 * W * v - 0.2))
            place_shape(shape, x + 0.5 * L * v, yc)
            x += L * v + rng.uniform(1.0, 4.0)

    # ---- road traffic (movers) ------------------------------------------ #
    half_lanes = range(n_lanes // 2)
    lanes_pos = [-(median / 2 + (m + 0.5) * lane_w) for m in half_lanes]
    lanes_neg = [median / 2 + (m + 0.5) * lane_w for m in half_lanes]
    road_k = world.layer(road_z)
    ego_x_last = x_ego0 + traj_len

    def add_vehicle(xc, yc, vel_m, kind_names):
        kind = rng.choice(len(kind_names), p=[k[2] for k in kind_names])
        fn, name, _ = kind_names[kind]
        shape = fn(rng, v, RAW[name])
        L, W = _shape_dims(shape)
        world.movers.append(
            Mover(shape, world.new_instance(),
                  (world.ci(xc) - L // 2, world.cj(yc) - W // 2, road_k),
                  (vel_m / v, 0.0)))

    moving = [(car_shape, 'moving-car', 0.85),
              (truck_shape, 'moving-truck', 0.05),
              (bus_shape, 'moving-bus', 0.05),
              (van_shape, 'moving-other-vehicle', 0.05)]
    n_onc = max(2, int((ego_x_last - x_ego0 + 2 * ext) / 50))
    for lane_y in lanes_neg:  # oncoming traffic
        for _ in range(n_onc):
            vel = -rng.uniform(0.6, 1.4)
            x0 = rng.uniform(x_ego0 + 10,
                             ego_x_last + ext - vel * max(n_frames, 1))
            add_vehicle(x0, lane_y, vel, moving)
    # same direction: one car ahead in the ego lane (never catches up)
    add_vehicle(x_ego0 + rng.uniform(15.0, 35.0), lanes_pos[-1],
                speed + rng.uniform(0.0, 0.3),
                [(car_shape, 'moving-car', 1.0)])
    for lane_y in lanes_pos[:-1]:
        for _ in range(max(1, n_onc // 2)):
            add_vehicle(
                rng.uniform(x_ego0 - 20, ego_x_last + ext), lane_y,
                rng.uniform(0.6, 1.6), moving)
    # bicyclists keep to the road edges: one oncoming on the far edge, others
    # ahead on the ego side, far enough that the ego car never reaches them
    for k in range(int(rng.integers(1, 3))):
        shape = rider_shape(rng, v, RAW['moving-bicyclist'])
        vb = rng.uniform(0.3, 0.6)
        if k == 0:
            xc, yc, vb = (x_ego0 + rng.uniform(10.0, 40.0) + vb * n_frames,
                          road_half - 0.8, -vb)
        else:
            xc = x_ego0 + 8.0 + (speed - vb) * n_frames + rng.uniform(0, 30)
            yc = -road_half + 0.6
        world.movers.append(
            Mover(shape, world.new_instance(),
                  (world.ci(xc), world.cj(yc), road_k), (vb / v, 0.0)))
    # a bicyclist waiting at a corner, a motorcyclist in oncoming traffic
    for (c0, _) in cross:
        if rng.random() < 0.5:
            place_shape(
                rider_shape(rng, v, RAW['bicyclist']),
                c0 - 3.0,
                road_half - 0.6,
                raw_base=road_k)
    if rng.random() < 0.5:
        shape = rider_shape(rng, v, RAW['moving-motorcyclist'], motor=True)
        world.movers.append(
            Mover(shape, world.new_instance(),
                  (world.ci(rng.uniform(x_ego0, ego_x_last + ext)),
                   world.cj(lanes_neg[0]), road_k),
                  (-rng.uniform(0.8, 1.4) / v, 0)))

    layout = dict(
        lane_width=round(lane_w, 3),
        lanes=n_lanes,
        median=round(median, 3),
        median_kind=median_kind,
        parking={
            str(k): w
            for k, w in park_w.items()
        },
        sidewalk={
            str(k): round(w, 3)
            for k, w in side_w.items()
        },
        curb=round(curb, 3),
        speed=round(speed, 3),
        cross_streets=len(cross),
        tree_avenue={
            str(k): bool(a)
            for k, a in avenue.items()
        })
    return Street(world=world, ego_cells=ego_cells, layout=layout)
