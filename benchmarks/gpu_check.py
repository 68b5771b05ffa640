"""One-shot GPU check: the CUDA paths measured and checked in one go.

For the day a GPU machine is at hand for a few minutes (budget: <= 8 min on
an H100/H200). Nothing is installed or downloaded: run it with the packages
already there (``benchmarks/gpu_check.sh`` installs carried wheels first).
Sections, each a table row or several:

1. **ray cast**: ``raycast_visibility_torch`` on the GPU equal, voxel for
   voxel, to the numba kernel on the real sample's scans (the demo's when the
   sample is absent), and its median time (target <= 2 ms);
2. **backbones**: forward + backward per frame at full resolution (batch 1,
   21-state priors), fp32 and AMP (fp16 autocast), for LMSCNet-SS,
   SemCity-AE, SSA-SC and JS3C-Net, beside the journal's A100 table (37, 47,
   163, 667 ms with priors);
3. **spconv**: SSA-SC and JS3C-Net logits on the GPU (spconv-cu12x) against
   the CPU spconv path, same weights, same frame;
4. **training**: ``configs/ssasc_prior.py`` for ``--train-iters`` iterations
   on the demo data under mmengine's Runner.

Without CUDA (the CI smoke test) the same code runs on the CPU where it can
(the torch ray cast against numba, one fp32 step per backbone, a short
training) and every CUDA row is marked skipped, so the script cannot rot
unnoticed. The CPU smoke is sized down (``--cpu-xy``, default 32 x 32): the
backbones and the training see a 32 x 32 x 32 cut-out of the grid next to
the sensor (all 32 heights, so the input widths are the real ones; the
points filtered to it, the sparse models built on its grid, SemCity-AE's
training queries scaled with the voxel count), not the 256 x 256 x 32 grid
(minutes a step on the CPU); the rows say so. On CUDA the full grid always
runs. Exit status 1 if any check fails.

Usage::

    python benchmarks/gpu_check.py --out gpu_check.md
    python benchmarks/gpu_check.py --train-iters 2 --demo-root DIR   # smoke
    python benchmarks/gpu_check.py --cpu-xy 256 256 ...  # full grid on a CPU
"""
import argparse
import math
import os
import os.path as osp
import statistics
import sys
import tempfile
import time
import traceback
from typing import Callable, List

REPO = osp.dirname(osp.dirname(osp.abspath(__file__)))
SAMPLE = osp.normpath(
    osp.join(REPO, '..', 'shared', 'data', 'semantickitti_mini'))
#: Journal (Martyniuk et al.) forward+backward ms per frame on an A100, with
#: the 21-state priors.
A100_MS = {'SSA-SC': 37, 'LMSCNet-SS': 47, 'SemCity-AE': 163, 'JS3C-Net': 667}
RAYCAST_TARGET_MS = 2.0
#: The SemanticKITTI grid (what every CUDA row measures).
FULL_DIMS = (256, 256, 32)
#: The CPU smoke's cut-out (``--cpu-xy``): x from the sensor on, centred in y
#: (the training y-flip keeps its points), all heights.
CPU_XY = (32, 32)

ROWS: List[tuple] = []


def row(section: str, what: str, result: str, reference: str,
        status: str) -> None:
    ROWS.append((section, what, result, reference, status))
    print(f'[{status}] {section}: {what}: {result} ({reference})', flush=True)


def section(name: str, fn: Callable[[], None]) -> None:
    """Run one section; an exception becomes a FAIL row, not a crash."""
    t0 = time.perf_counter()
    try:
        fn()
    except Exception as e:  # noqa: B902 - report every failure, go on
        traceback.print_exc()
        row(name, 'section', f'{type(e).__name__}: {e}'[:300], '-', 'FAIL')
    print(f'--- {name}: {time.perf_counter() - t0:.1f} s', flush=True)


def _times(fn: Callable[[], object], device, warmup: int,
           iters: int) -> List[float]:
    """Milliseconds of ``iters`` calls after ``warmup`` (CUDA-synced)."""
    return _bench('bench_models').timeit(fn, device, warmup, iters)


def _scans(demo_root: str) -> List[tuple]:
    """(path, z_offset) of the real sample's first scans, else the demo's."""
    from sscp_plugin.fileio import layout
    if osp.isdir(SAMPLE):
        return [(layout.scan_path(SAMPLE, s, 0), 1)
                for s in ('00', '01', '02', '03')
                if osp.isfile(layout.scan_path(SAMPLE, s, 0))]
    frames = layout.list_sequence_frames(demo_root, '00', 'bin')[:4]
    return [(layout.scan_path(demo_root, '00', f), 0) for f in frames]


def smoke_box(xy) -> tuple:
    """``(lo, dims)`` of the CPU smoke's cut-out of the grid for ``xy``
    voxels in x and y: from the sensor on in x, centred in y, all heights;
    None for the full grid."""
    x, y = (int(v) for v in xy)
    full_x, full_y, full_z = FULL_DIMS
    if not (0 < x <= full_x and 0 < y <= full_y and x % 16 == 0
            and y % 16 == 0):
        raise ValueError(f'--cpu-xy: multiples of 16 up to {full_x} x '
                         f'{full_y}, got {x} x {y}')
    if (x, y) == (full_x, full_y):
        return None
    return (0, (full_y - y) // 2, 0), (x, y, full_z)


def box_name(box) -> str:
    """How a row names the size it ran at."""
    if box is None:
        return 'full grid'
    return 'x'.join(str(d) for d in box[1]) + ' cut-out'


def box_grid(box) -> dict:
    """The ``grid`` (model config) of the cut-out ``box = (lo, dims)``."""
    from sscp_plugin.core.grid import SEMANTIC_KITTI_GRID as G
    lo, dims = box
    return dict(
        min_bound=tuple(G.min_bound[i] + lo[i] * G.voxel_size
                        for i in range(3)),
        dims=tuple(dims))


def cut_out(inputs: dict, data_sample, box) -> tuple:
    """A packed sample (``PackSSCInputs``'s inputs and data sample)
    restricted to ``box = (lo, dims)``: the prior and ``gt_ssc`` sliced, the
    points (and their labels) filtered to the box."""
    import torch

    from sscp_plugin.core.grid import SEMANTIC_KITTI_GRID as G
    lo, dims = box
    sl = tuple(slice(a, a + d) for a, d in zip(lo, dims))
    inputs = dict(inputs)
    inputs['prior'] = inputs['prior'][sl].contiguous()
    if inputs.get('points') is not None:
        xyz = inputs['points'][:, :3]
        mn = torch.tensor(box_grid(box)['min_bound'], dtype=xyz.dtype)
        mx = mn + torch.tensor(dims, dtype=xyz.dtype) * G.voxel_size
        keep = ((xyz >= mn) & (xyz < mx)).all(1)
        if not keep.any():
            raise RuntimeError(f'no point of the frame in the cut-out {box}')
        for k in ('points', 'pts_semantic_mask', 'gt_pts_semantic_mask'):
            if inputs.get(k) is not None:
                inputs[k] = inputs[k][keep]
    sample = data_sample.clone()
    if 'gt_ssc' in sample:
        sample.gt_ssc = sample.gt_ssc[sl].contiguous()
    return inputs, sample


class SmokeCutOut:
    """Last ``post_pipeline`` step of the CPU smoke training: the packed
    sample cut to ``box`` (:func:`cut_out`)."""

    def __init__(self, lo, dims) -> None:
        self.box = (tuple(lo), tuple(dims))

    def __call__(self, results: dict) -> dict:
        inputs, sample = cut_out(results['inputs'], results['data_samples'],
                                 self.box)
        return dict(inputs=inputs, data_samples=sample)


# --------------------------------------------------------------------------- #
def check_raycast(device, demo_root: str, iters: int) -> None:
    import torch

    from sscp_plugin.core.grid import SEMANTIC_KITTI_GRID
    from sscp_plugin.fileio import read_scan
    from sscp_plugin.ops import raycast_visibility, raycast_visibility_torch
    scans = _scans(demo_root)
    if not scans:
        raise RuntimeError(f'no scan found (sample {SAMPLE}, demo '
                           f'{demo_root})')
    if device.type != 'cuda':
        scans = scans[:1]  # the torch path on the CPU takes ~1 s a scan
    times, same = [], []
    for path, z_off in scans:
        grid = SEMANTIC_KITTI_GRID.with_z_offset(z_off)
        pts = read_scan(path)
        ref = raycast_visibility(pts, grid)
        tp = torch.from_numpy(pts).to(device)
        vis = raycast_visibility_torch(tp, grid).cpu().numpy()
        same.append(float((vis == ref).mean()))
        if device.type == 'cuda':
            times += _times(lambda: raycast_visibility_torch(tp, grid), device,
                            3, iters)
    where = f'{len(scans)} scan(s) of {osp.dirname(osp.dirname(scans[0][0]))}'
    row('ray cast', f'torch on {device.type} = numba, {where}',
        f'{min(same):.6%} identical voxels (worst scan)', '100 %',
        'ok' if min(same) == 1.0 else 'FAIL')
    if device.type == 'cuda':
        med = statistics.median(times)
        row('ray cast', f'CUDA time per scan (median of {len(times)})',
            f'{med:.2f} ms', f'<= {RAYCAST_TARGET_MS} ms',
            'ok' if med <= RAYCAST_TARGET_MS else 'slow')
    else:
        row('ray cast', 'CUDA time per scan', '-', '<= 2 ms',
            'skipped (no CUDA)')


# --------------------------------------------------------------------------- #
def _bench(name: str):
    """A module of ``benchmarks/`` (not an installed package)."""
    import importlib.util
    spec = importlib.util.spec_from_file_location(
        f'_bench_{name}', osp.join(REPO, 'benchmarks', f'{name}.py'))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _have_spconv() -> bool:
    try:
        import spconv.pytorch  # noqa: F401
    except ImportError:
        return False
    return True


SPARSE = ('SSA-SC', 'JS3C-Net')


def _model_and_batch(name: str, seed: int = 0, box=None):
    """The backbone ``name`` (21 states) and a one-frame batch: the full
    grid, or with ``box = (lo, dims)`` its cut-out (:func:`cut_out`)."""
    import numpy as np
    import torch
    from mmengine.dataset import pseudo_collate

    from sscp_plugin.models import SSASC, JS3CNet, LMSCNetSS, SemCityAE
    torch.manual_seed(seed)
    np.random.seed(seed)
    if name in ('LMSCNet-SS', 'SemCity-AE'):
        batch = _bench('bench_models').make_batch(21, seed)
        model = LMSCNetSS(num_states=21) if name == 'LMSCNet-SS' else \
            SemCityAE(num_states=21)
        if box is not None and name == 'SemCity-AE':
            # its training queries per frame, scaled with the voxel count
            share = math.prod(box[1]) / math.prod(FULL_DIMS)
            model.num_train_queries = round(model.num_train_queries * share)
    else:
        sp = _bench('bench_models_spconv')
        points, labels, _ = sp.load_scan(sp.DEFAULT_SCAN)
        batch = sp.make_batch(points, labels, 21, seed)
        cls = SSASC if name == 'SSA-SC' else JS3CNet
        model = cls(num_states=21, grid=None if box is None else box_grid(box))
    if box is not None:
        first = {k: v[0] for k, v in batch['inputs'].items()}
        inputs, sample = cut_out(first, batch['data_samples'][0], box)
        batch = pseudo_collate([dict(inputs=inputs, data_samples=sample)])
    return model, batch


def check_backbones(device, models: List[str], iters: int, box=None) -> None:
    """``box``: the CPU smoke's cut-out (:func:`smoke_box`); CUDA always
    measures the full grid."""
    import torch
    cuda = device.type == 'cuda'
    if cuda:
        box = None
    for name in models:
        if name in SPARSE and not _have_spconv():
            row('backbones', f'{name} fwd+bwd', '-', f'A100 {A100_MS[name]} '
                'ms', 'skipped (spconv not installed)')
            continue
        model, batch = _model_and_batch(name, box=box)
        model = model.to(device).train()
        for amp in (False, True):
            label = f'{name} fwd+bwd, {"AMP fp16" if amp else "fp32"}'
            if amp and not cuda:
                row('backbones', label, '-', f'A100 {A100_MS[name]} ms',
                    'skipped (no CUDA)')
                continue

            def step():
                with torch.autocast('cuda', dtype=torch.float16, enabled=amp):
                    data = model.data_preprocessor(batch, True)
                    loss, _ = model.parse_losses(model(**data, mode='loss'))
                loss.backward()
                model.zero_grad(set_to_none=True)

            t = _times(step, device, 2 if cuda else 0, iters if cuda else 1)
            med = statistics.median(t)
            if not math.isfinite(med):
                raise RuntimeError(f'{label}: no timing')
            ref = A100_MS[name]
            if cuda:
                peak = torch.cuda.max_memory_allocated(device) / 2**30
                torch.cuda.reset_peak_memory_stats(device)
                row(
                    'backbones', label,
                    f'{med:.1f} ms (x{med / ref:.2f} of the A100; peak '
                    f'{peak:.1f} GiB)', f'A100 {ref} ms', 'ok')
            else:
                row('backbones', f'{label} (CPU smoke, {box_name(box)})',
                    f'{med:.0f} ms', f'A100 {ref} ms (full grid)',
                    'ran; A100 comparison skipped')
        model = None  # free it before the next backbone
        if cuda:
            torch.cuda.empty_cache()


# --------------------------------------------------------------------------- #
def check_spconv(device) -> None:
    import torch
    why = 'no CUDA' if device.type != 'cuda' else (
        None if _have_spconv() else 'spconv not installed')
    if why:
        for name in SPARSE:
            row('spconv', f'{name} logits, GPU vs CPU spconv', '-',
                'argmax >= 99.9 % equal', f'skipped ({why})')
        return
    for name in SPARSE:
        model, batch = _model_and_batch(name)
        model.eval()
        with torch.no_grad():
            data = model.data_preprocessor(batch, False)
            cpu = model(**data, mode='tensor').float()
            model_gpu = model.to(device)
            data = model_gpu.data_preprocessor(batch, False)
            gpu = model_gpu(**data, mode='tensor').float().cpu()
        diff = (gpu - cpu).abs().max().item()
        scale = cpu.abs().max().item()
        agree = (gpu.argmax(1) == cpu.argmax(1)).float().mean().item()
        row(
            'spconv', f'{name} logits, GPU vs CPU spconv',
            f'argmax {agree:.4%} equal, max |diff| {diff:.2e} (logits up to '
            f'{scale:.1f})', 'argmax >= 99.9 % equal',
            'ok' if agree >= 0.999 else 'FAIL')
        del model, model_gpu
        torch.cuda.empty_cache()


# --------------------------------------------------------------------------- #
def check_training(device, demo_root: str, iters: int, box=None) -> None:
    """``box``: the CPU smoke's cut-out (:func:`smoke_box`: the packed
    samples cut to it, the model built on its grid); CUDA always trains on
    the full grid."""
    from mmengine.config import Config
    from mmengine.runner import Runner

    from sscp_plugin.demo import ensure_demo_data
    from sscp_plugin.fileio import layout
    from sscp_plugin.registry import TRANSFORMS
    from sscp_plugin.utils import add_epoch_seed_hook
    if device.type == 'cuda':
        box = None
    root = ensure_demo_data(demo_root, progress=False) \
        if not osp.isdir(layout.sequences_root(demo_root)) else demo_root
    cfg = Config.fromfile(osp.join(REPO, 'configs', 'ssasc_prior.py'))
    n_frames = len(layout.list_sequence_frames(root, '00', 'bin'))
    bs = cfg.train_dataloader.batch_size
    per_epoch = max(1, min(iters, n_frames // bs))
    epochs = math.ceil(iters / per_epoch)
    with tempfile.TemporaryDirectory() as work_dir:
        cfg.merge_from_dict({
            'work_dir': work_dir,
            'log_level': 'WARNING',
            'train_dataloader.num_workers': 2,
            'train_dataloader.persistent_workers': False,
            'train_dataloader.dataset.data_root': root,
            'train_dataloader.dataset.pseudo_label_root': root,
            'train_dataloader.dataset.sequences': ['00'],
            'train_dataloader.dataset.z_offset': 0,
            'train_dataloader.dataset.max_frames': per_epoch * bs,
            'train_cfg.max_epochs': epochs,
            'train_cfg.val_interval': epochs + 1,
            'default_hooks.checkpoint.interval': epochs,
        })
        if box is not None:
            TRANSFORMS.register_module(
                name='GpuCheckSmokeCutOut', module=SmokeCutOut, force=True)
            cfg.train_dataloader.dataset.post_pipeline.append(
                dict(type='GpuCheckSmokeCutOut', lo=box[0], dims=box[1]))
            cfg.model.grid = box_grid(box)
        cfg.val_cfg = cfg.val_dataloader = cfg.val_evaluator = None
        cfg.test_cfg = cfg.test_dataloader = cfg.test_evaluator = None
        add_epoch_seed_hook(cfg)
        runner = Runner.from_cfg(cfg)
        t0 = time.perf_counter()
        runner.train()
        wall = time.perf_counter() - t0
        done = runner.iter
        loss = runner.message_hub.get_scalar('train/loss').current()
        ckpt = osp.isfile(osp.join(work_dir, f'epoch_{epochs}.pth'))
    ok = done == epochs * per_epoch and math.isfinite(loss) and ckpt
    row(
        'training', f'configs/ssasc_prior.py on the demo data, '
        f'{device.type}, batch {bs}' +
        ('' if box is None else f' (CPU smoke, {box_name(box)})'),
        f'{done} iterations in {wall:.1f} s ({wall / max(done, 1):.2f} s '
        f'per iteration, data loading included), last loss {loss:.3f}, '
        f'checkpoint {"written" if ckpt else "MISSING"}',
        f'{iters} iterations requested', 'ok' if ok else 'FAIL')


# --------------------------------------------------------------------------- #
def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--out', help='also write the Markdown table here')
    p.add_argument(
        '--iters',
        type=int,
        default=20,
        help='timed runs per CUDA measurement (default 20)')
    p.add_argument('--train-iters', type=int, default=20)
    p.add_argument(
        '--demo-root',
        default=osp.join(REPO, 'data', 'sscp_demo'),
        help='demo data (generated there if missing)')
    p.add_argument(
        '--models', nargs='+', default=list(A100_MS), choices=list(A100_MS))
    p.add_argument(
        '--cpu-xy',
        type=int,
        nargs=2,
        default=list(CPU_XY),
        metavar=('X', 'Y'),
        help='without CUDA: the backbones and the training on an X x Y x 32 '
        'cut-out of the grid (default 32 32; 256 256 = the full grid, '
        'minutes a step); ignored on CUDA')
    p.add_argument(
        '--skip',
        nargs='*',
        default=[],
        choices=['raycast', 'backbones', 'spconv', 'training'])
    args = p.parse_args()
    try:
        box = smoke_box(args.cpu_xy)
    except ValueError as e:
        p.error(str(e))
    t_start = time.perf_counter()
    import torch

    import sscp_plugin  # noqa: F401  (registers; numba's fork-safe layer)
    cuda = torch.cuda.is_available()
    device = torch.device('cuda' if cuda else 'cpu')
    if cuda:
        box = None  # the full grid, always
    gpu = torch.cuda.get_device_name(device) if cuda else 'none'
    try:
        import spconv
        spconv_v = getattr(spconv, '__version__', '?')
    except ImportError:
        spconv_v = 'not installed'
    header = (f'torch {torch.__version__}, CUDA {torch.version.cuda}, GPU: '
              f'{gpu}, spconv {spconv_v}, {os.cpu_count()} CPUs')
    print(header, flush=True)
    if not cuda:
        row('device', 'CUDA', 'not available', '-',
            'skipped (CPU fallback: CUDA rows skipped)')
    steps = dict(
        raycast=lambda: check_raycast(device, args.demo_root, args.iters),
        backbones=lambda: check_backbones(
            device, args.models, args.iters, box=box),
        spconv=lambda: check_spconv(device),
        training=lambda: check_training(
            device, args.demo_root, args.train_iters, box=box))
    for name, fn in steps.items():
        if name not in args.skip:
            section(name, fn)
    total = time.perf_counter() - t_start
    lines = [
        f'gpu_check: {header}; {total:.0f} s in all', '',
        '| section | check | result | reference | status |',
        '|---|---|---|---|---|'
    ] + [f'| {" | ".join(r)} |' for r in ROWS]
    text = '\n'.join(lines) + '\n'
    print('\n' + text)
    if args.out:
        from sscp_plugin.fileio import atomic_write_bytes
        atomic_write_bytes(args.out, text.encode())
    return 1 if any(r[4] == 'FAIL' for r in ROWS) else 0


if __name__ == '__main__':
    sys.exit(main())
