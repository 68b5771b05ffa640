"""Simulated HDL-64E-like spinning lidar for the synthetic demo dataset.

:func:`cast_rays` casts one ray per (beam, azimuth step) against a
:class:`~sscp_plugin.demo.city.StreetWorld` with a numba 3D DDA
(Amanatides-Woo) that also records every cell a ray passes through or hits
(the "seen" masks behind ``.invalid`` / ``.occluded``); returns stay inside
the cell they hit, so the scans agree voxel for voxel with the ground truth
(docs/demo_recipe.md#the-demo-data).
"""
from typing import Dict, Optional, Sequence

import numpy as np
from numba import njit, prange

from ..core.label_map import SEMANTIC_KITTI

__all__ = [
    'hdl64_elevations', 'ray_directions', 'cast_rays', 'remission_model'
]

#: Return points are kept this far (metres) inside the faces of their cell.
CELL_MARGIN = 1e-3


def hdl64_elevations(beams: int = 64) -> np.ndarray:
    """Beam elevations (degrees, top first) of an HDL-64E-like sensor.

    The HDL-64E has an upper block of 32 lasers from +2.0 deg to -8.33 deg
    (about 1/3 deg apart) and a lower block of 32 lasers from -8.83 deg to
    -24.8 deg (about 1/2 deg apart). Other beam counts interpolate that
    table, so the vertical field of view stays the same.

    Args:
        beams: Number of beams (>= 2).

    Returns:
        np.ndarray: (beams,) float64 elevations in degrees, decreasing.

    Examples:
        >>> hdl64_elevations(4).round(2).tolist()
        [2.0, -5.0, -13.98, -24.8]
        >>> e = hdl64_elevations()
        >>> e.shape, round(float(e.max()), 1), round(float(e.min()), 1)
        ((64,), 2.0, -24.8)
    """
    if int(beams) != beams or beams < 2:
        raise ValueError(f'beams must be an integer >= 2, got {beams!r}')
    table = np.concatenate(
        [np.linspace(2.0, -8.33, 32),
         np.linspace(-8.83, -24.8, 32)])
    if beams == 64:
        return table
    return np.interp(np.linspace(0, 63, int(beams)), np.arange(64), table)


def ray_directions(elevations_deg: np.ndarray,
                   azimuth_steps: int,
                   azimuth_phase: float = 0.0) -> np.ndarray:
    """Unit ray directions of one revolution, beam-major.

    Args:
        elevations_deg: (B,) beam elevations in degrees.
        azimuth_steps: Firings per revolution and beam (A).
        azimuth_phase: Fraction of one azimuth step added to every azimuth
            (in [0, 1)); a random phase per scan avoids identical rays.

    Returns:
        np.ndarray: (B * A, 3) float64; ray ``b * A + a`` is beam ``b`` at
        azimuth ``2 pi (a + phase) / A`` (counter-clockwise from +x).

    Examples:
        >>> d = ray_directions(np.array([0.0]), 4)
        >>> np.round(d, 6).tolist()[1]
        [0.0, 1.0, 0.0]
    """
    if int(azimuth_steps) != azimuth_steps or azimuth_steps < 1:
        raise ValueError(f'azimuth_steps must be a positive integer, got '
                         f'{azimuth_steps!r}')
    elev = np.deg2rad(np.asarray(elevations_deg, dtype=np.float64))
    az = 2 * np.pi * (np.arange(int(azimuth_steps)) + azimuth_phase) / \
        int(azimuth_steps)
    ce, se = np.cos(elev)[:, None], np.sin(elev)[:, None]
    dirs = np.stack([
        ce * np.cos(az)[None], ce * np.sin(az)[None],
        np.broadcast_to(se, (elev.size, az.size))
    ],
                    axis=-1)
    return np.ascontiguousarray(dirs.reshape(-1, 3))


@njit(parallel=True, cache=True)
def _cast_rays_kernel(origin, dirs, noise, max_range, labels, ground_h,
                      ground_raw, world_min, voxel, seen, local_seen,
                      local_off, margin):  # pragma: no cover - numba
    n_rays = dirs.shape[0]
    nx, ny, nz = labels.shape
    lx, ly, lz = local_seen.shape
    points = np.zeros((n_rays, 3), dtype=np.float64)
    raw_out = np.zeros(n_rays, dtype=np.uint16)
    cell_out = np.full(n_rays, -1, dtype=np.int64)
    ox, oy, oz = origin[0], origin[1], origin[2]
    inf = np.inf
    for r in prange(n_rays):
        dx, dy, dz = dirs[r, 0], dirs[r, 1], dirs[r, 2]
        i = int(np.floor((ox - world_min[0]) / voxel))
        j = int(np.floor((oy - world_min[1]) / voxel))
        k = int(np.floor((oz - world_min[2]) / voxel))
        if i < 0 or j < 0 or k < 0 or i >= nx or j >= ny or k >= nz:
            continue
        # distance along the ray to the next boundary on each axis
        if dx > 0:
            sx, tmx, tdx = 1, ((i + 1) * voxel + world_min[0] - ox) / dx, \
                voxel / dx
        elif dx < 0:
            sx, tmx, tdx = -1, (i * voxel + world_min[0] - ox) / dx, \
                -voxel / dx
        else:
            sx, tmx, tdx = 0, inf, inf
        if dy > 0:
            sy, tmy, tdy = 1, ((j + 1) * voxel + world_min[1] - oy) / dy, \
                voxel / dy
        elif dy < 0:
            sy, tmy, tdy = -1, (j * voxel + world_min[1] - oy) / dy, \
                -voxel / dy
        else:
            sy, tmy, tdy = 0, inf, inf
        if dz > 0:
            sz, tmz, tdz = 1, ((k + 1) * voxel + world_min[2] - oz) / dz, \
                voxel / dz
        elif dz < 0:
            sz, tmz, tdz = -1, (k * voxel + world_min[2] - oz) / dz, \
                -voxel / dz
        else:
            sz, tmz, tdz = 0, inf, inf
        t_in = 0.0
        while t_in <= max_range:
            t_ex = min(tmx, tmy, tmz)
            seen[i, j, k] = 1
            a, b, c = i - local_off[0], j - local_off[1], k - local_off[2]
            if 0 <= a < lx and 0 <= b < ly and 0 <= c < lz:
                local_seen[a, b, c] = 1
            lab = labels[i, j, k]
            t_hit = -1.0
            raw = np.uint16(0)
            if lab != 0:
                t_hit, raw = t_in, lab
            else:
                h = ground_h[i, j]
                if oz + t_in * dz < h:  # entered below the surface (curb)
                    t_hit, raw = t_in, ground_raw[i, j]
                elif dz < 0 and oz + t_ex * dz < h:
                    t_hit, raw = (h - oz) / dz, ground_raw[i, j]
            if t_hit >= 0.0:
                if t_hit <= max_range:
                    t = t_hit + noise[r]
                    t = min(max(t, t_in), t_ex)
                    cmin0 = i * voxel + world_min[0]
                    cmin1 = j * voxel + world_min[1]
                    cmin2 = k * voxel + world_min[2]
                    px = min(
                        max(ox + t * dx, cmin0 + margin),
                        cmin0 + voxel - margin)
                    py = min(
                        max(oy + t * dy, cmin1 + margin),
                        cmin1 + voxel - margin)
                    pz = min(
                        max(oz + t * dz, cmin2 + margin),
                        cmin2 + voxel - margin)
                    points[r, 0] = px - ox
                    points[r, 1] = py - oy
                    points[r, 2] = pz - oz
                    raw_out[r] = raw
                    cell_out[r] = (i * ny + j) * nz + k
                break
            if tmx <= tmy and tmx <= tmz:
                i += sx
                t_in = tmx
                tmx += tdx
                if i < 0 or i >= nx:
                    break
            elif tmy <= tmz:
                j += sy
                t_in = tmy
                tmy += tdy
                if j < 0 or j >= ny:
                    break
            else:
                k += sz
                t_in = tmz
                tmz += tdz
                if k < 0 or k >= nz:
                    break
    return points, raw_out, cell_out


def cast_rays(
    world,
    origin_cell: Sequence[int],
    dirs: np.ndarray,
    noise: np.ndarray,
    max_range: float = 80.0,
    seen: Optional[np.ndarray] = None,
    local_seen: Optional[np.ndarray] = None,
    local_offset: Sequence[int] = (0, 0, 0)
) -> Dict[str, np.ndarray]:
    """Cast rays from a lattice point of the world and collect the returns.

    Args:
        world: A :class:`~sscp_plugin.demo.city.StreetWorld`
            (movers stamped as wanted).
        origin_cell: World cell ``(i, j)`` of the sensor; the sensor sits
            at the lower x/y corner of that column at z = 0 (a lattice point,
            so the frame's SSC volume is an exact crop of the world).
        dirs: (R, 3) unit directions.
        noise: (R,) range noise in metres (kept inside the hit cell).
        max_range: Returns farther than this are dropped.
        seen: Optional (X, Y, Z) uint8 world mask; cells traversed or hit
            are set to 1 (accumulated over scans).
        local_seen: Optional uint8 mask of a sub-volume (the frame's SSC
            volume) set the same way.
        local_offset: World cell of ``local_seen[0, 0, 0]``.

    Returns:
        dict: ``points`` (M, 3) float64 in the sensor frame (sensor at the
        origin), ``raw`` (M,) uint16 raw class ids, ``cell`` (M,) int64 flat
        world cell index of each return, ``ray`` (M,) int64 index of the ray.
    """
    dirs = np.ascontiguousarray(dirs, dtype=np.float64)
    noise = np.ascontiguousarray(noise, dtype=np.float64)
    if dirs.ndim != 2 or dirs.shape[1] != 3 or noise.shape != dirs.shape[:1]:
        raise ValueError(f'dirs must be (R, 3) and noise (R,), got '
                         f'{dirs.shape} and {noise.shape}')
    if seen is None:
        seen = np.zeros(world.labels.shape, dtype=np.uint8)
    elif seen.shape != world.labels.shape or seen.dtype != np.uint8:
        raise ValueError(f'seen must be uint8 of shape {world.labels.shape}, '
                         f'got {seen.dtype} {seen.shape}')
    if local_seen is None:
        local_seen = np.zeros((1, 1, 1), dtype=np.uint8)
        local_offset = (-(10**9), -(10**9), -(10**9))
    elif local_seen.dtype != np.uint8:
        raise ValueError(f'local_seen must be uint8, got {local_seen.dtype}')
    origin = world.lattice_point(origin_cell)
    pts, raw, cell = _cast_rays_kernel(
        origin, dirs, noise, float(max_range), world.labels,
        world.ground_height, world.ground_raw,
        np.asarray(world.min_bound, dtype=np.float64),
        float(world.voxel_size), seen, local_seen,
        np.asarray(local_offset, dtype=np.int64), CELL_MARGIN)
    ray = np.flatnonzero(cell >= 0)
    return dict(points=pts[ray], raw=raw[ray], cell=cell[ray], ray=ray)


#: Mean remission per class name (a weak, noisy cue like the real sensor's).
_REMISSION_BY_NAME: Dict[str, float] = {
    'road': 0.22,
    'parking': 0.24,
    'sidewalk': 0.30,
    'other-ground': 0.27,
    'terrain': 0.36,
    'building': 0.33,
    'fence': 0.30,
    'other-structure': 0.31,
    'vegetation': 0.42,
    'trunk': 0.28,
    'pole': 0.35,
    'traffic-sign': 0.85,
    'other-object': 0.30,
    'car': 0.18,
    'bicycle': 0.25,
    'bus': 0.22,
    'motorcycle': 0.22,
    'truck': 0.20,
    'other-vehicle': 0.21,
    'person': 0.27,
    'bicyclist': 0.26,
    'motorcyclist': 0.24,
}


def _remission_lut() -> np.ndarray:
    lut = np.full(2**16, 0.3, dtype=np.float64)
    for raw, name in SEMANTIC_KITTI.raw_labels.items():
        static = name[len('moving-'):] if name.startswith('moving-') else name
        lut[raw] = _REMISSION_BY_NAME.get(static, 0.3)
    return lut


_REMISSION_LUT = _remission_lut()


def remission_model(raw: np.ndarray, points: np.ndarray,
                    rng: np.random.Generator) -> np.ndarray:
    """Per-point remission in [0, 1]: class mean, range falloff and noise.

    Args:
        raw: (N,) raw class ids.
        points: (N, 3) sensor-frame points.
        rng: Random generator (determinism).

    Returns:
        np.ndarray: (N,) float32 remission.
    """
    dist = np.linalg.norm(points, axis=1)
    falloff = 1.0 - 0.25 * np.clip(dist / 80.0, 0.0, 1.0)
    rem = _REMISSION_LUT[np.asarray(raw, dtype=np.int64)] * falloff
    rem = rem + rng.normal(0.0, 0.05, size=rem.shape)
    return np.clip(rem, 0.0, 0.99).astype(np.float32)
