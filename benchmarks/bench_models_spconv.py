"""Time SSA-SC and JS3C-Net (spconv 2) at full resolution (256 x 256 x 32).

For each model and prior configuration it reports, per frame at batch 1:

* ``train``: one training step's forward + backward (``mode='loss'``: the
  model's own losses — SSA-SC weighted CE + Lovász, JS3C-Net uncertainty-
  weighted segmentation + completion CE);
* ``infer``: one ``mode='predict'`` forward under ``torch.inference_mode``.

Prior configurations: ``2`` = vanilla (SSA-SC: binary occupancy; JS3C-Net:
no prior), ``21`` = semantics + visibility (SSA-SC: 704-channel BEV input;
JS3C-Net: one-hot pseudo-labels + the EMPTY channel).

The scan is a real SemanticKITTI frame when one is found (``--scan``, by
default the shared sample ``sequences/00/velodyne/000000.bin`` with its
``labels/000000.label``), else a synthetic ~120k-point scan (ground plane +
walls seen from the sensor). The prior is the scan's own voxel occupancy
with random states elsewhere, the target random; neither changes the cost.

Usage::

    python benchmarks/bench_models_spconv.py                   # CPU, all
    python benchmarks/bench_models_spconv.py --device cuda --iters 10
    python benchmarks/bench_models_spconv.py --models js3c --states 21
"""
import argparse
import os.path as osp
from typing import Optional, Tuple

import numpy as np
import torch
from bench_models import time_model  # same directory (benchmarks/)
from mmengine.dataset import pseudo_collate

from sscp_plugin.core.grid import SEMANTIC_KITTI_GRID
from sscp_plugin.models import SSASC, JS3CNet
from sscp_plugin.structures import SSCDataSample

GRID = SEMANTIC_KITTI_GRID
HERE = osp.dirname(osp.abspath(__file__))
DEFAULT_SCAN = osp.normpath(
    osp.join(HERE, '..', '..', 'shared', 'data', 'semantickitti_mini',
             'sequences', '00', 'velodyne', '000000.bin'))


def synthetic_scan(n: int = 120_000, seed: int = 0) -> np.ndarray:
    """A lidar-like scan: ground ring + two walls + clutter, (n, 4)."""
    g = np.random.default_rng(seed)
    k = n // 2
    r = np.sqrt(g.uniform(2.5**2, 60**2, k))
    a = g.uniform(-np.pi, np.pi, k)
    ground = np.stack(
        [r * np.cos(a), r * np.sin(a), -1.73 + g.normal(0, 0.03, k)], 1)
    m = n // 4
    walls = np.stack([
        g.uniform(0, 60, m),
        np.where(g.random(m) < 0.5, -12.0, 9.0) + g.normal(0, 0.05, m),
        g.uniform(-1.7, 3.0, m)
    ], 1)
    c = n - k - m
    clutter = np.stack([
        g.uniform(-40, 50, c),
        g.uniform(-20, 20, c),
        g.uniform(-1.7, 1.0, c)
    ], 1)
    xyz = np.concatenate([ground, walls, clutter])
    return np.concatenate([xyz, g.random((n, 1))], 1).astype(np.float32)


def load_scan(path: Optional[str]) -> Tuple[np.ndarray, np.ndarray, str]:
    """(points (N, 4), train-id labels (N,), description)."""
    if path and osp.isfile(path):
        from sscp_plugin.core.label_map import SEMANTIC_KITTI
        from sscp_plugin.fileio.semantickitti import (read_point_labels,
                                                      read_scan)
        pts = read_scan(path)
        lab_path = path.replace('velodyne', 'labels').replace('.bin', '.label')
        if osp.isfile(lab_path):
            labels = SEMANTIC_KITTI.raw_to_train(
                read_point_labels(lab_path, num_points=len(pts)))
        else:
            labels = np.random.default_rng(0).integers(0, 20, len(pts))
        return pts, labels.astype(np.int64), f'{path} ({len(pts):,} points)'
    pts = synthetic_scan()
    labels = np.random.default_rng(1).integers(0, 20, len(pts))
    return pts, labels, f'synthetic ({len(pts):,} points)'


def make_batch(points: np.ndarray,
               labels: np.ndarray,
               num_states: int,
               seed: int = 0) -> dict:
    """One full-resolution frame as the pipeline would pack it."""
    g = torch.Generator().manual_seed(seed)
    dims = GRID.dims
    occ = torch.from_numpy(GRID.voxelize(points))
    prior = torch.randint(1, num_states, dims, generator=g)
    prior = torch.where(occ, torch.zeros_like(prior), prior)
    gt = torch.where(
        torch.rand(dims, generator=g) < 0.08,
        torch.randint(1, 20, dims, generator=g), 0)
    gt[torch.rand(dims, generator=g) < 0.05] = 255
    sample = SSCDataSample(
        metainfo=dict(num_states=num_states, token='00/000000', z_offset=0))
    sample.gt_ssc = gt.to(torch.uint8)
    inputs = dict(
        prior=prior.to(torch.uint8),
        points=torch.from_numpy(points),
        pts_semantic_mask=torch.from_numpy(labels),
        gt_pts_semantic_mask=torch.from_numpy(labels))
    return pseudo_collate([dict(inputs=inputs, data_samples=sample)])


def build(name: str, num_states: int) -> torch.nn.Module:
    """The wrapper ``name`` for ``num_states`` prior states."""
    if name == 'ssasc':
        return SSASC(num_states=num_states)
    return JS3CNet(num_states=num_states)


def main() -> None:
    """Parse the options and print one timing row per case."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--device', default='cpu')
    parser.add_argument(
        '--models',
        nargs='+',
        default=['ssasc', 'js3c'],
        choices=['ssasc', 'js3c'])
    parser.add_argument('--states', nargs='+', type=int, default=[2, 21])
    parser.add_argument(
        '--scan',
        default=DEFAULT_SCAN,
        help='velodyne .bin (synthetic scan if missing)')
    parser.add_argument('--warmup', type=int, default=1)
    parser.add_argument('--iters', type=int, default=2)
    parser.add_argument(
        '--threads',
        type=int,
        default=0,
        help='torch threads (0: leave the default)')
    parser.add_argument('--no-infer', action='store_true')
    parser.add_argument('--no-train', action='store_true')
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    device = torch.device(args.device)
    points, labels, desc = load_scan(args.scan)
    print(f'device={device} threads={torch.get_num_threads()} '
          f'torch={torch.__version__} grid={GRID.dims} batch=1 '
          f'warmup={args.warmup} iters={args.iters} scan={desc}')
    if device.type == 'cuda':
        print(f'gpu={torch.cuda.get_device_name(device)}')
    for name in args.models:
        for states in args.states:
            torch.manual_seed(0)
            np.random.seed(0)
            model = build(name, states).to(device)
            nparam = sum(p.numel() for p in model.parameters())
            batch = make_batch(points, labels, states)
            row = f'{name:6s} S={states:2d} params={nparam:,}'
            row += time_model(model, batch, device, args)
            print(row, flush=True)


if __name__ == '__main__':
    main()
