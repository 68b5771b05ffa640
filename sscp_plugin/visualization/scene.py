"""Backend-independent description of what an SSC picture shows.

A picture is a row of :class:`Panel` objects (scan, prior, prediction,
ground truth), each knowing its grid and how its voxels are drawn:
**solid** voxels (classes of label grids and of the prior, the class-less
OCCUPIED state of geometry-only priors) as cubes in 3-D and as the top-most
voxel of a column in the bird's-eye view; **dot** voxels (the prior's
EMPTY) as small points; nothing for empty (0) and ignore (255) voxels and
the prior's UNKNOWN, whose dark grey is the prior panel's canvas, so
unobserved space reads as dark.
"""
from dataclasses import dataclass, field, replace
from typing import List, Optional, Sequence, Tuple

import numpy as np

from ..core.grid import SEMANTIC_KITTI_GRID, VoxelGrid
from ..core.label_map import IGNORE_INDEX, SEMANTIC_KITTI
from ..core.prior_states import PriorStates
from ..utils.arrays import to_numpy
from .colors import (BACKGROUND_COLOR, UNKNOWN_COLOR, as_palette,
                     height_colors, label_colors, prior_state_lut,
                     prior_state_names)

__all__ = [
    'Panel', 'labels_panel', 'prior_panel', 'scan_panel', 'sample_grid',
    'legend_entries', 'PANEL_KINDS'
]

PANEL_KINDS = ('labels', 'prior', 'points')
LegendEntry = Tuple[str, Tuple[int, int, int]]


def sample_grid(dims: Sequence[int],
                z_offset: int = 0,
                base: VoxelGrid = SEMANTIC_KITTI_GRID) -> VoxelGrid:
    """``base`` with the sample's ``dims`` and ``z_offset``.

    Reduced grids (tests, crops) keep the origin and voxel size of ``base``.

    Examples:
        >>> sample_grid((8, 8, 4), 1).dims, sample_grid((8, 8, 4), 1).z_offset
        ((8, 8, 4), 1)
    """
    dims = tuple(int(d) for d in dims)
    return replace(base, dims=dims, z_offset=int(z_offset or 0))


@dataclass
class Panel:
    """One panel of a picture.

    Args:
        title: Text above the panel.
        kind: ``'labels'`` (train ids, ``[x, y, z]``), ``'prior'`` (state
            ids, ``[x, y, z]``) or ``'points'`` (an ``(N, >=3)`` scan).
        grid: Geometry of the sample (dims = the grids' shape).
        data: The grid or the points.
        states: The prior layout (``kind='prior'`` only).
        palette: ``(C, 3)`` RGB train-id palette.
        class_names: The C train-id names (index 0 = ``'empty'``).
        name: Short key used in file names (``'scan'``, ``'prior'``,
            ``'pred'``, ``'gt'``).

    Examples:
        >>> g = VoxelGrid(dims=(4, 4, 2))
        >>> labels = np.zeros((4, 4, 2), np.uint8); labels[1, 2, 0] = 9
        >>> p = labels_panel(labels, g, 'GT', name='gt')
        >>> int(p.solid_mask().sum()), [n for n, _ in p.legend()]
        (1, ['road'])
    """

    title: str
    kind: str
    grid: VoxelGrid
    data: np.ndarray
    states: Optional[PriorStates] = None
    palette: np.ndarray = field(default_factory=lambda: SEMANTIC_KITTI.palette)
    class_names: Sequence[str] = tuple(SEMANTIC_KITTI.class_names)
    name: str = ''

    def __post_init__(self) -> None:
        if self.kind not in PANEL_KINDS:
            raise ValueError(f'panel {self.title!r}: kind must be one of '
                             f'{PANEL_KINDS}, got {self.kind!r}')
        self.palette = as_palette(self.palette)
        data = np.asarray(self.data)
        if self.kind == 'points':
            if data.ndim != 2 or data.shape[1] < 3:
                raise ValueError(f'panel {self.title!r}: points must be '
                                 f'(N, >=3), got shape {data.shape}')
        else:
            if data.ndim != 3 or tuple(data.shape) != tuple(self.grid.dims):
                raise ValueError(
                    f'panel {self.title!r}: expected an [x, y, z] grid of '
                    f'shape {tuple(self.grid.dims)}, got shape {data.shape}')
            if data.dtype.kind not in 'iub':
                raise ValueError(f'panel {self.title!r}: grid values must be '
                                 f'integer ids, got dtype {data.dtype}')
        if self.kind == 'prior':
            if self.states is None:
                raise ValueError(f'panel {self.title!r}: a prior panel needs '
                                 'its PriorStates layout')
            if data.size and int(data.max()) >= self.states.num_states:
                raise ValueError(
                    f'panel {self.title!r}: prior state ids reach '
                    f'{int(data.max())} but the layout has '
                    f'{self.states.num_states} states (wrong num_states?)')
        if self.kind == 'labels' and data.size:
            bad = (data >= len(self.palette)) & (data != IGNORE_INDEX)
            if bad.any():
                raise ValueError(
                    f'panel {self.title!r}: label ids '
                    f'{np.unique(data[bad])[:10].tolist()} are outside '
                    f'0..{len(self.palette) - 1} and not {IGNORE_INDEX}')
        self.data = data
        self.name = self.name or self.kind

    # ------------------------------------------------------------------ #
    @property
    def num_classes(self) -> int:
        """Train ids including 0 (20 for SemanticKITTI)."""
        return len(self.palette)

    @property
    def canvas_color(self) -> Tuple[int, int, int]:
        """Colour of whatever is not drawn (UNKNOWN for priors)."""
        return UNKNOWN_COLOR if self.kind == 'prior' else BACKGROUND_COLOR

    def solid_mask(self) -> np.ndarray:
        """Bool ``[x, y, z]`` of the voxels drawn as cubes."""
        d = self.data
        if self.kind == 'labels':
            return (d > 0) & (d < self.num_classes)
        if self.kind == 'prior':
            if self.states.semantic:
                return d < self.states.num_classes
            return d == self.states.occupied
        raise ValueError('a points panel has no voxels')

    def dot_mask(self) -> Optional[np.ndarray]:
        """Bool ``[x, y, z]`` of the voxels drawn as dots (prior EMPTY)."""
        if self.kind == 'prior' and self.states.empty is not None:
            return self.data == self.states.empty
        return None

    def voxel_colors(self, idx: np.ndarray) -> np.ndarray:
        """uint8 RGB of the voxels ``idx`` (``(N, 3)`` indices)."""
        vals = self.data[idx[:, 0], idx[:, 1], idx[:, 2]]
        if self.kind == 'labels':
            return label_colors(vals, self.palette)
        return prior_state_lut(self.states,
                               self.palette)[vals.astype(np.int64)]

    def grid_colors(self) -> np.ndarray:
        """uint8 RGB ``[x, y, z, 3]`` of every voxel (not-drawn voxels get
        the canvas colour)."""
        if self.kind == 'labels':
            d = np.where(self.data == IGNORE_INDEX, 0, self.data)
            rgb = label_colors(d, self.palette)
            rgb[~self.solid_mask()] = self.canvas_color
            return rgb
        if self.kind == 'prior':
            return prior_state_lut(self.states,
                                   self.palette)[self.data.astype(np.int64)]
        raise ValueError('a points panel has no voxels')

    def points_in_grid(self) -> Tuple[np.ndarray, np.ndarray]:
        """``(xyz, voxel_idx)`` of the scan points inside the grid."""
        idx, keep = self.grid.points_to_voxels(self.data)
        return (np.asarray(self.data[keep, :3], dtype=np.float64), idx[keep])

    def point_colors(self, xyz: np.ndarray) -> np.ndarray:
        """Height colours (viridis over the grid's z range)."""
        return height_colors(xyz[:, 2], self.grid.min_bound[2],
                             self.grid.max_bound[2])

    def legend(self) -> List[LegendEntry]:
        """``(name, rgb)`` of every class/state present in the panel."""
        if self.kind == 'points':
            return []
        present = np.zeros(max(256, self.num_classes), dtype=bool)
        present[np.unique(self.data)] = True
        if self.kind == 'labels':
            return [(str(self.class_names[c]),
                     tuple(int(v) for v in self.palette[c]))
                    for c in range(1, self.num_classes) if present[c]]
        lut = prior_state_lut(self.states, self.palette)
        names = prior_state_names(self.states, self.class_names)
        for s, label in ((self.states.empty, 'prior: empty (seen free)'),
                         (self.states.unknown, 'prior: unknown'),
                         (self.states.occupied, 'prior: occupied')):
            if s is not None:
                names[s] = label
        return [(names[s], tuple(int(v) for v in lut[s]))
                for s in range(self.states.num_states) if present[s]]


# --------------------------------------------------------------------------- #
def labels_panel(labels,
                 grid: VoxelGrid,
                 title: str,
                 name: str = 'labels',
                 palette: Optional[Sequence] = None,
                 class_names: Optional[Sequence[str]] = None) -> Panel:
    """Panel of a train-id grid (prediction or GT; 255 = ignore)."""
    return Panel(
        title,
        'labels',
        grid,
        to_numpy(labels),
        palette=as_palette(palette),
        class_names=tuple(class_names or SEMANTIC_KITTI.class_names),
        name=name)


def prior_panel(prior,
                states: PriorStates,
                grid: VoxelGrid,
                title: str = 'prior',
                palette: Optional[Sequence] = None,
                class_names: Optional[Sequence[str]] = None) -> Panel:
    """Panel of an index-encoded prior grid (state ids)."""
    return Panel(
        title,
        'prior',
        grid,
        to_numpy(prior),
        states=states,
        palette=as_palette(palette),
        class_names=tuple(class_names or SEMANTIC_KITTI.class_names),
        name='prior')


def scan_panel(points, grid: VoxelGrid, title: str = 'scan') -> Panel:
    """Panel of a lidar scan ``(N, >=3)`` (coloured by height)."""
    return Panel(title, 'points', grid, to_numpy(points), name='scan')


def legend_entries(panels: Sequence[Panel]) -> List[LegendEntry]:
    """The union of the panels' legends: classes in palette order, then the
    prior's EMPTY / UNKNOWN / OCCUPIED entries."""
    seen = {}
    for panel in panels:
        for name, rgb in panel.legend():
            seen.setdefault(name, rgb)
    order = {n: i for i, n in enumerate(panels[0].class_names)} \
        if panels else {}
    classes = sorted(
        ((n, c) for n, c in seen.items() if not n.startswith('prior:')),
        key=lambda e: order.get(e[0], len(order)))
    states = [(n, c) for n, c in seen.items() if n.startswith('prior:')]
    return classes + states
