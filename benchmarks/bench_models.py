"""Time LMSCNet-SS and SemCity-AE at full resolution (256 x 256 x 32).

For each model and prior width (2 = vanilla, 21 = semantics + visibility)
it reports, per frame at batch 1:

* ``train``: one training step's forward + backward (``mode='loss'`` on a
  random prior and target; SemCity decodes ``--queries`` training queries);
* ``infer``: one ``mode='predict'`` forward under ``torch.inference_mode``
  (SemCity: dense decoding of all 2,097,152 voxels).

The preprocessor's one-hot expansion is included (it runs on the device).
Usage::

    python benchmarks/bench_models.py                      # CPU, all cases
    python benchmarks/bench_models.py --device cuda --iters 10
    python benchmarks/bench_models.py --models lmscnet --states 21 --no-infer
"""
import argparse
import statistics
import time
from typing import Callable, List

import torch
from mmengine.dataset import pseudo_collate

from sscp_plugin.models import LMSCNetSS, SemCityAE
from sscp_plugin.structures import SSCDataSample

DIMS = (256, 256, 32)


def make_batch(num_states: int, seed: int = 0) -> dict:
    """One full-resolution frame with a random prior and target."""
    g = torch.Generator().manual_seed(seed)
    prior = torch.randint(0, num_states, DIMS, generator=g).to(torch.uint8)
    occ = torch.rand(DIMS, generator=g) < 0.08
    gt = torch.where(occ, torch.randint(1, 20, DIMS, generator=g), 0)
    gt[torch.rand(DIMS, generator=g) < 0.05] = 255
    sample = SSCDataSample(
        metainfo=dict(num_states=num_states, token='08/000000'))
    sample.gt_ssc = gt.to(torch.uint8)
    return pseudo_collate(
        [dict(inputs=dict(prior=prior), data_samples=sample)])


def _sync(device: torch.device) -> None:
    """Wait for queued CUDA work (no-op on CPU)."""
    if device.type == 'cuda':
        torch.cuda.synchronize(device)


def timeit(fn: Callable[[], None], device: torch.device, warmup: int,
           iters: int) -> List[float]:
    """Milliseconds of each of ``iters`` calls after ``warmup`` calls."""
    for _ in range(warmup):
        fn()
    _sync(device)
    times = []
    for _ in range(iters):
        t0 = time.perf_counter()
        fn()
        _sync(device)
        times.append(1000 * (time.perf_counter() - t0))
    return times


def time_model(model: torch.nn.Module, batch: dict, device: torch.device,
               args: argparse.Namespace) -> str:
    """Time a training step (forward + backward) and inference of
    ``model`` on ``batch`` (per ``args.warmup`` / ``args.iters`` /
    ``args.no_train`` / ``args.no_infer``); returns the row's columns."""
    row = ''
    if not args.no_train:
        model.train()

        def train_step():
            data = model.data_preprocessor(batch, True)
            loss, _ = model.parse_losses(model(**data, mode='loss'))
            loss.backward()
            model.zero_grad(set_to_none=True)

        t = timeit(train_step, device, args.warmup, args.iters)
        row += (f'  train fwd+bwd {statistics.median(t):9.1f} ms '
                f'(min {min(t):.1f})')
    if not args.no_infer:
        model.eval()

        def infer():
            with torch.inference_mode():
                data = model.data_preprocessor(batch, False)
                model(**data, mode='predict')

        t = timeit(infer, device, args.warmup, args.iters)
        row += (f'  infer {statistics.median(t):9.1f} ms '
                f'(min {min(t):.1f})')
    if device.type == 'cuda':
        peak = torch.cuda.max_memory_allocated(device) / 2**30
        row += f'  peak mem {peak:.2f} GiB'
        torch.cuda.reset_peak_memory_stats(device)
    return row


def build(name: str, num_states: int, queries: int) -> torch.nn.Module:
    """The wrapper ``name`` with ``num_states`` prior states."""
    if name == 'lmscnet':
        return LMSCNetSS(num_states=num_states)
    return SemCityAE(num_states=num_states, num_train_queries=queries)


def main() -> None:
    """Parse the options and print one timing row per case."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--device', default='cpu')
    parser.add_argument(
        '--models',
        nargs='+',
        default=['lmscnet', 'semcity'],
        choices=['lmscnet', 'semcity'])
    parser.add_argument('--states', nargs='+', type=int, default=[2, 21])
    parser.add_argument('--warmup', type=int, default=1)
    parser.add_argument('--iters', type=int, default=2)
    parser.add_argument(
        '--queries',
        type=int,
        default=400_000,
        help='SemCity training queries per frame')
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
    print(f'device={device} threads={torch.get_num_threads()} '
          f'torch={torch.__version__} grid={DIMS} batch=1 '
          f'warmup={args.warmup} iters={args.iters}')
    if device.type == 'cuda':
        print(f'gpu={torch.cuda.get_device_name(device)}')
    for name in args.models:
        for states in args.states:
            torch.manual_seed(0)
            model = build(name, states, args.queries).to(device)
            nparam = sum(p.numel() for p in model.parameters())
            batch = make_batch(states)
            row = f'{name:8s} S={states:2d} params={nparam:,}'
            row += time_model(model, batch, device, args)
            print(row, flush=True)
            del model


if __name__ == '__main__':
    main()
