"""A slow, straightforward reference of SemanticKITTI's SSC generator.

Written separately from :mod:`sscp_plugin.ssc_labels` (plain Python loops,
``collections.Counter``, float32 scalars) from the rules of the official
tool (``jbehley/voxelizer``: ``gen_data.cpp``, ``voxelize_utils.cpp``,
``VoxelGrid.cpp``, ``KittiReader.cpp``). Only for small grids: every voxel
walks its ray in Python.

Inputs are plain arrays (no files): ``scans`` a list of (N, 3) float32 in
each scan's own frame, ``labels`` a list of (N,) ints (lower 16 bits used),
``poses`` (velodyne-frame 4 x 4 float32 poses).
"""
import math
from collections import Counter

import numpy as np

F32 = np.float32


def keep_point(x, y, z, min_range=2.5, max_range=70.0, hide_car=True):
    rng = F32(math.sqrt(F32(F32(F32(x * x) + F32(y * y)) + F32(z * z))))
    if rng < F32(min_range) or rng > F32(max_range):
        return False
    if hide_car and x < 3.0 and x > -2.0 and abs(y) < 2.0:
        return False
    return True


def mat_mul(a, b):
    out = np.zeros((4, 4), F32)
    for r in range(4):
        for c in range(4):
            acc = F32(a[r, 0] * b[0, c])
            for k in range(1, 4):
                acc = F32(acc + F32(a[r, k] * b[k, c]))
            out[r, c] = acc
    return out


def apply(ap, x, y, z):
    res = []
    for r in range(3):
        acc = F32(ap[r, 0] * x)
        acc = F32(acc + F32(ap[r, 1] * y))
        acc = F32(acc + F32(ap[r, 2] * z))
        res.append(F32(acc + ap[r, 3]))
    return res


class RefGrid:
    """The official ``VoxelGrid`` for one frame."""

    def __init__(self, dims, offset, res):
        self.nx, self.ny, self.nz = dims
        self.off = [F32(v) for v in offset]
        self.res = F32(res)
        self.hist = {}  # (i, j, k) -> Counter of labels

    def insert(self, p, label):
        ijk = [
            int(math.floor(F32(F32(p[a] - self.off[a]) / self.res)))
            for a in range(3)
        ]
        if not all(0 <= ijk[a] < (self.nx, self.ny, self.nz)[a]
                   for a in range(3)):
            return
        self.hist.setdefault(tuple(ijk), Counter())[int(label)] += 1

    def occupied(self, ijk):
        return ijk in self.hist

    def label(self, ijk):
        counts = self.hist.get(ijk)
        if not counts:
            return 0
        best, best_n = 0, 0
        for lab in sorted(counts):
            if counts[lab] > best_n:
                best, best_n = lab, counts[lab]
        return best

    # -- the official occludedBy, with its memo ----------------------- #
    def occluded_by(self, ijk, end, memo):
        half = 0.5 * float(self.res)
        pos = list(ijk)
        size = (self.nx, self.ny, self.nz)
        nxt, dlt, step, out = [0] * 3, [0] * 3, [0] * 3, [0] * 3
        for a in range(3):
            centre = F32(
                float(F32(self.off[a] + F32(F32(pos[a]) * self.res))) + half)
            d = F32(F32(end[a]) - centre)
            if d < 0:
                nxt[a] = F32(-half / float(d))
                dlt[a] = F32(-self.res / d)
                step[a], out[a] = -1, 0
            else:
                # IEEE division: a zero direction gives +-inf (the sign of
                # zero counts: -0.0 gives -inf, as in the official C++)
                with np.errstate(divide='ignore'):
                    nxt[a] = F32(np.float64(half) / np.float64(d))
                    dlt[a] = F32(self.res / d)
                step[a], out[a] = 1, size[a]
        end_v = [
            int(F32(F32(F32(end[a]) - self.off[a]) / self.res))
            for a in range(3)
        ]
        walked = []
        answer = -1
        while True:
            if min(pos) < 0 or any(pos[a] >= size[a] for a in range(3)):
                break
            if self.occupied(tuple(pos)):
                answer = tuple(pos)
                break
            walked.append(tuple(pos))
            bits = (4 if nxt[0] < nxt[1] else 0) + (
                2 if nxt[0] < nxt[2] else 0) + (1 if nxt[1] < nxt[2] else 0)
            a = [2, 1, 2, 1, 2, 2, 0, 0][bits]
            pos[a] += step[a]
            nxt[a] = F32(nxt[a] + dlt[a])
            if pos[a] == out[a]:
                break
            if pos == end_v:
                break
        for w in walked:
            memo[w] = answer
        return answer

    def shell_order(self):
        nx, ny, nz = self.nx, self.ny, self.nz
        for o in range(min(nx, int(math.ceil(0.5 * ny)))):
            for j in range(ny):
                for k in range(nz):
                    yield (nx - o - 1, j, k)
            for jj in (o, ny - o - 1):
                for i in range(nx - o - 1):
                    for k in range(nz):
                        yield (i, jj, k)

    def occlusions(self, sensor=(0.0, 0.0, 0.0)):
        memo, occl = {}, {}
        for v in self.shell_order():
            if v not in memo:
                memo[v] = self.occluded_by(v, sensor, memo)
            occl[v] = memo[v]
        return occl

    def invalid(self, occl, positions):
        inv = dict(occl)
        for position in positions:
            memo = {}
            for v in self.shell_order():
                if inv.get(v, -1) == -1:
                    continue
                if v not in memo:
                    memo[v] = self.occluded_by(v, position, memo)
                inv[v] = _min_occluder(inv[v], memo[v])
        return inv


def _min_occluder(a, b):
    # -1 (seen) beats any occluder; between occluders only "is it the
    # voxel itself" matters later, so either may be kept
    if a == -1 or b == -1:
        return -1
    return a


def reference_frame(scans,
                    labels,
                    poses,
                    frame,
                    window,
                    dims,
                    offset,
                    res,
                    inverse,
                    min_range=2.5,
                    max_range=70.0,
                    hide_car=True):
    """The four grids of ``frame`` as dicts of ``(i, j, k)`` -> value, or
    None when the official tool would skip the frame.

    ``inverse`` is the float32 4 x 4 inverse to use (the official tool's is
    Eigen's; the library's copy of it is tested against Eigen's bits in
    ``test_pose_inverse.py``). Every scan, the anchor's own included, is
    moved by ``inverse(P_frame) . P_scan``, as the official tool does.
    """
    n = len(scans)
    # KittiReader: scans t+1 .. t+window, clamped; the last frame's own
    # scan is its only "later" scan
    later = list(range(min(n - 1, frame + 1), min(n, frame + window + 1)))
    if not any(int(v) & 0xFFFF for s in later for v in labels[s]):
        return None
    own = RefGrid(dims, offset, res)
    acc = RefGrid(dims, offset, res)
    inv_anchor = inverse(poses[frame])
    positions = []
    for s in [frame] + later:  # the anchor scan, then every later one
        ap = mat_mul(inv_anchor, poses[s])
        for (x, y, z), lab in zip(scans[s], labels[s]):
            x, y, z = F32(x), F32(y), F32(z)
            if keep_point(x, y, z, min_range, max_range, hide_car):
                acc.insert(apply(ap, x, y, z), int(lab) & 0xFFFF)
    for s in later:
        ap = mat_mul(inv_anchor, poses[s])
        positions.append([ap[0, 3], ap[1, 3], ap[2, 3]])
    ap = mat_mul(inv_anchor, poses[frame])
    for (x, y, z), lab in zip(scans[frame], labels[frame]):
        x, y, z = F32(x), F32(y), F32(z)
        if keep_point(x, y, z, min_range, max_range, hide_car):
            own.insert(apply(ap, x, y, z), int(lab) & 0xFFFF)
    occl = acc.occlusions()
    inv = acc.invalid(occl, positions)
    grids = dict(bin={}, label={}, occluded={}, invalid={})
    for i in range(dims[0]):
        for j in range(dims[1]):
            for k in range(dims[2]):
                v = (i, j, k)
                grids['bin'][v] = int(own.label(v) > 0)
                grids['label'][v] = acc.label(v)
                grids['occluded'][v] = int(occl.get(v, -1) != -1)
                grids['invalid'][v] = int(
                    inv.get(v, -1) != -1 and inv.get(v) != v)
    return grids


def to_array(grid_dict, dims, dtype):
    out = np.zeros(dims, dtype)
    for v, value in grid_dict.items():
        out[v] = value
    return out
