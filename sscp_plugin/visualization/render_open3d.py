"""Headless 3-D panels with open3d's ``OffscreenRenderer`` (Filament).

:func:`render_panel_open3d` draws a panel's solid voxels as one batched
mesh of their visible faces (shading baked into the vertex colours, unlit,
no post-processing: the palette colours come out unchanged) and the
prior's EMPTY voxels and scans as point clouds, from behind and above the
sensor. :func:`open3d_status` first renders a tiny scene in a child process
(without a renderer Filament aborts or hangs the process) and caches the
verdict. The system packages and the open3d traps avoided here:
docs/visualization.md#renderers.
"""
import importlib.util
import os
import signal
import subprocess
import sys
from typing import Dict, Optional, Sequence, Tuple

import numpy as np

from .geometry import voxel_surface_mesh
from .scene import Panel

__all__ = [
    'open3d_status', 'reset_open3d_status', 'render_panel_open3d',
    'camera_for_grid', 'PROBE_TIMEOUT_ENV'
]

#: Environment variable overriding the probe timeout (seconds).
PROBE_TIMEOUT_ENV = 'SSCP_OPEN3D_PROBE_TIMEOUT'
_DEFAULT_TIMEOUT = 120.0
_MARK = 'SSCP_OPEN3D_PROBE_OK'

_PROBE = f'''
import numpy as np
import open3d as o3d
from open3d.visualization import rendering
o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)
r = rendering.OffscreenRenderer(32, 32)
m = o3d.geometry.TriangleMesh.create_box(1.0, 1.0, 1.0)
m.paint_uniform_color([1.0, 0.0, 0.0])
mat = rendering.MaterialRecord()
mat.shader = 'defaultUnlit'
r.scene.add_geometry('box', m, mat)
r.setup_camera(60.0, [0.5, 0.5, 0.5], [3.0, 3.0, 3.0], [0.0, 0.0, 1.0])
img = np.asarray(r.render_to_image())
assert img.shape == (32, 32, 3), img.shape
assert len(np.unique(img.reshape(-1, 3), axis=0)) > 1, 'blank image'
print({_MARK!r}, o3d.__version__, flush=True)
'''

#: Background of a fresh OffscreenRenderer (never changed, see below).
_DEFAULT_BACKGROUND = (255, 255, 255)
_STATUS: Dict[str, Tuple[bool, str]] = {}
_RENDERERS: Dict[Tuple[int, int], object] = {}


def _timeout(timeout: Optional[float]) -> float:
    if timeout is not None:
        return float(timeout)
    env = os.environ.get(PROBE_TIMEOUT_ENV)
    return float(env) if env else _DEFAULT_TIMEOUT


def _probe(timeout: float) -> Tuple[bool, str]:
    if importlib.util.find_spec('open3d') is None:
        return False, 'open3d is not installed (pip install open3d-cpu)'
    try:
        proc = subprocess.run([sys.executable, '-c', _PROBE],
                              capture_output=True,
                              text=True,
                              timeout=timeout,
                              env=dict(os.environ))
    except subprocess.TimeoutExpired:
        return False, (f'the open3d offscreen-renderer probe hung for '
                       f'{timeout:.0f} s (no working EGL/Vulkan?)')
    out = (proc.stdout or '') + (proc.stderr or '')
    tail = ' | '.join(line.strip() for line in out.strip().splitlines()[-3:]
                      if line.strip())
    if proc.returncode == 0 and _MARK in proc.stdout:
        version = proc.stdout.split(_MARK, 1)[1].split()[0]
        return True, f'open3d {version} offscreen rendering works'
    if proc.returncode < 0:
        try:
            sig = signal.Signals(-proc.returncode).name
        except ValueError:
            sig = f'signal {-proc.returncode}'
        how = f'crashed with {sig}'
    else:
        how = f'failed (exit code {proc.returncode})'
    hint = ''
    if 'libusb' in out or 'libEGL' in out or 'libGL' in out:
        hint = ' (missing system libraries: apt-get install libusb-1.0-0 ' \
               'libegl1 libgl1)'
    elif 'Vulkan' in out or 'EGL' in out:
        hint = (' (no renderer: apt-get install libvulkan1 '
                'mesa-vulkan-drivers for software Vulkan)')
    return False, (f'the open3d offscreen-renderer probe {how}{hint}: '
                   f'{tail[-400:]}')


def open3d_status(timeout: Optional[float] = None,
                  refresh: bool = False) -> Tuple[bool, str]:
    """Whether open3d can render offscreen here, and why (cached).

    The first call renders a 32 x 32 test scene in a child process (so a
    crash or hang of the renderer cannot take this process down); later
    calls return the cached answer.

    Args:
        timeout: Seconds to wait for the child (default 120, or the
            ``SSCP_OPEN3D_PROBE_TIMEOUT`` environment variable).
        refresh: Probe again even if an answer is cached.

    Returns:
        tuple: ``(ok, reason)``.
    """
    if refresh or 'status' not in _STATUS:
        _STATUS['status'] = _probe(_timeout(timeout))
    return _STATUS['status']


def reset_open3d_status() -> None:
    """Forget the cached probe verdict (tests, changed environment)."""
    _STATUS.clear()


# --------------------------------------------------------------------------- #
def camera_for_grid(grid) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(center, eye, up)``: behind and above the sensor, looking forward
    and down at the grid (the sensor sits on the grid's ``x = min`` face)."""
    lo = np.asarray(grid.min_bound, dtype=np.float64)
    ext = np.asarray(grid.dims, dtype=np.float64) * grid.voxel_size
    cy = lo[1] + ext[1] / 2
    reach = max(ext[0], ext[1])
    center = np.array([lo[0] + 0.45 * ext[0], cy, lo[2]])
    eye = np.array([lo[0] - 0.22 * reach, cy, lo[2] + ext[2] + 0.55 * reach])
    return center, eye, np.array([0.0, 0.0, 1.0])


def _t_points(xyz: np.ndarray, rgb: np.ndarray):
    """A tensor ``PointCloud`` (float32 positions, colours in 0..1)."""
    import open3d as o3d
    pc = o3d.t.geometry.PointCloud(
        o3d.core.Tensor(np.ascontiguousarray(xyz, dtype=np.float32)))
    pc.point.colors = o3d.core.Tensor(
        np.ascontiguousarray(np.asarray(rgb) / 255.0, dtype=np.float32))
    return pc


def _t_mesh(vertices: np.ndarray, triangles: np.ndarray, rgb: np.ndarray):
    """A tensor ``TriangleMesh`` with per-vertex colours."""
    import open3d as o3d
    mesh = o3d.t.geometry.TriangleMesh()
    mesh.vertex.positions = o3d.core.Tensor(
        np.ascontiguousarray(vertices, dtype=np.float32))
    mesh.vertex.colors = o3d.core.Tensor(
        np.ascontiguousarray(np.asarray(rgb) / 255.0, dtype=np.float32))
    mesh.triangle.indices = o3d.core.Tensor(
        np.ascontiguousarray(triangles, dtype=np.int32))
    return mesh


def _renderer(width: int, height: int):
    """The process's one offscreen renderer, of size ``(width, height)``.

    Only one renderer is ever alive: with two, Filament aborts the process
    when it exits (``destroying MaterialInstance ... still in use``). A
    new size replaces the old renderer.
    """
    import gc

    from open3d.visualization import rendering
    key = (int(width), int(height))
    if key not in _RENDERERS:
        for old in list(_RENDERERS):
            _RENDERERS.pop(old).scene.clear_geometry()
        gc.collect()
        r = rendering.OffscreenRenderer(*key)
        r.scene.view.set_post_processing(False)
        _RENDERERS[key] = r
    return _RENDERERS[key]


def render_panel_open3d(panel: Panel,
                        size: Sequence[int] = (480, 400),
                        point_size: float = 2.0,
                        dot_size: float = 1.0,
                        dot_stride: int = 3,
                        fov: float = 55.0) -> np.ndarray:
    """Render one panel in 3-D.

    Call :func:`open3d_status` first (this function assumes a working
    renderer; without one the process may abort).

    Args:
        panel: What to draw.
        size: ``(width, height)`` in pixels.
        point_size: Pixel size of scan points.
        dot_size: Pixel size of the prior's EMPTY dots.
        dot_stride: Draw the EMPTY voxels of every ``dot_stride``-th ``x``
            and ``y`` column only (1 = all).
        fov: Vertical field of view in degrees.

    Returns:
        np.ndarray: uint8 RGB ``(height, width, 3)``.
    """
    import open3d as o3d
    from open3d.visualization import rendering
    o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)
    width, height = (int(s) for s in size)
    r = _renderer(width, height)
    scene = r.scene
    scene.clear_geometry()

    def material(pt: float = 1.0):
        m = rendering.MaterialRecord()
        m.shader = 'defaultUnlit'
        m.point_size = float(pt)
        return m

    geometries = []  # (name, tensor geometry, material), kept referenced
    if panel.kind == 'points':
        xyz, _ = panel.points_in_grid()
        if len(xyz):
            geometries.append(('scan', _t_points(xyz, panel.point_colors(xyz)),
                               material(point_size)))
    else:
        v, t, c = voxel_surface_mesh(panel.solid_mask(), panel.grid_colors(),
                                     panel.grid)
        if len(v):
            geometries.append(('voxels', _t_mesh(v, t, c), material()))
        dots = panel.dot_mask()
        if dots is not None and dot_stride > 1:
            # a sparse lattice of the free space lets the surfaces below it
            # show through (Filament's transparent point shader crashes on
            # the software Vulkan driver, so no alpha here)
            lattice = np.zeros(dots.shape[:2], dtype=bool)
            lattice[::dot_stride, ::dot_stride] = True
            dots = dots & lattice[:, :, None]
        if dots is not None and dots.any():
            idx = np.argwhere(dots)
            geometries.append(
                ('empty',
                 _t_points(
                     panel.grid.voxel_centers(idx),
                     panel.voxel_colors(idx)), material(dot_size)))
    for name, geometry, mat in geometries:
        scene.add_geometry(name, geometry, mat)
    center, eye, up = camera_for_grid(panel.grid)
    r.setup_camera(float(fov), center, eye, up)
    img = np.array(np.asarray(r.render_to_image())[..., :3], dtype=np.uint8)
    canvas = tuple(panel.canvas_color)
    if canvas != _DEFAULT_BACKGROUND:
        # paint the canvas where nothing was drawn (depth = far plane)
        # rather than with scene.set_background (it made renders hang,
        # docs/visualization.md#renderers)
        depth = np.asarray(r.render_to_depth_image())
        img[depth >= 1.0] = canvas
    scene.clear_geometry()
    del geometries
    return np.ascontiguousarray(img)
