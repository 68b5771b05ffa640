"""Profile a training step of a config: where does the wall time go?

Builds the config's Runner exactly as ``tools/train.py`` does (demo data
generated if missing), then times ``--steps`` training iterations (after
``--warmup`` ones) phase by phase, the way mmengine's train loop runs them:

* ``data``: the next batch from the train dataloader (the pipeline of its
  frames in the main process when ``num_workers=0``);
* ``preprocess``: the model's data preprocessor (one-hot of the priors);
* ``forward``: the forward pass and the loss;
* ``backward``: ``optim_wrapper.backward``;
* ``optimizer``: ``optim_wrapper.step`` + ``zero_grad``.

With ``num_workers=0`` it also times every transform of the train pipeline
(one line per transform, milliseconds per frame), so the data phase can be
read transform by transform.

Usage::

    python benchmarks/profile_train_step.py \\
        configs/demo/lmscnet-ss_prior_demo.py
    python benchmarks/profile_train_step.py CONFIG --threads 1 --steps 30 \\
        --cfg-options randomness.seed=1
"""
import argparse
import os
import statistics
import sys
import tempfile
import time
from collections import defaultdict


def parse_args() -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('config')
    p.add_argument(
        '--threads',
        type=int,
        default=2,
        help='torch and numba threads (default 2)')
    p.add_argument('--steps', type=int, default=30)
    p.add_argument('--warmup', type=int, default=3)
    p.add_argument(
        '--cfg-options',
        nargs='+',
        default=[],
        help='KEY=VALUE overrides, as in tools/train.py')
    return p.parse_args()


class _Timed:
    """A pipeline transform that records its own wall time."""

    def __init__(self, transform, store):
        self.transform = transform
        self.store = store
        self.name = type(transform).__name__

    def __call__(self, results):
        t0 = time.perf_counter()
        out = self.transform(results)
        self.store[self.name].append(time.perf_counter() - t0)
        return out


def main() -> None:
    args = parse_args()
    os.environ.setdefault('NUMBA_NUM_THREADS', str(max(args.threads, 1)))
    import numba
    import torch
    from mmengine.config import DictAction

    import sscp_plugin  # noqa: F401  (registers; numba's fork-safe layer)
    from sscp_plugin.cli import train as train_cli
    from sscp_plugin.cli.demo_data import prepare_demo_data
    numba.set_num_threads(min(args.threads, numba.config.NUMBA_NUM_THREADS))
    torch.set_num_threads(args.threads)

    opts = argparse.ArgumentParser()
    opts.add_argument('--cfg-options', nargs='+', action=DictAction)
    cfg_options = opts.parse_args(
        ['--cfg-options', *args.cfg_options]).cfg_options \
        if args.cfg_options else None
    with tempfile.TemporaryDirectory() as work_dir:
        targs = train_cli.parse_args([args.config, '--work-dir', work_dir])
        targs.cfg_options = cfg_options
        cfg = train_cli.setup_cfg(targs)
        cfg.log_level = 'WARNING'
        prepare_demo_data(cfg)
        runner = train_cli.build_runner(cfg)
        loader = runner.build_dataloader(runner._train_dataloader)
        dataset = loader.dataset
        per_transform = defaultdict(list)
        workers = loader.num_workers
        if workers == 0:
            tf = dataset.pipeline.transforms
            tf[:] = [_Timed(t, per_transform) for t in tf]
        optim = runner.build_optim_wrapper(runner.optim_wrapper)
        model = runner.model
        model.train()
        phases = defaultdict(list)
        batches = iter(loader)
        total = args.warmup + args.steps
        for step in range(total):
            if step == args.warmup:
                per_transform.clear()
            t = [time.perf_counter()]
            try:
                batch = next(batches)
            except StopIteration:
                batches = iter(loader)
                batch = next(batches)
            t.append(time.perf_counter())
            data = model.data_preprocessor(batch, True)
            t.append(time.perf_counter())
            losses = model(**data, mode='loss')
            loss, _ = model.parse_losses(losses)
            t.append(time.perf_counter())
            optim.backward(loss)
            t.append(time.perf_counter())
            optim.step()
            optim.zero_grad()
            t.append(time.perf_counter())
            if step >= args.warmup:
                for name, a, b in zip(
                    ('data', 'preprocess', 'forward', 'backward', 'optimizer'),
                        t[:-1], t[1:]):
                    phases[name].append(b - a)
                phases['step'].append(t[-1] - t[0])

    batch_size = loader.batch_size
    print(f'\n{args.config}: {args.steps} steps after {args.warmup} warm-up, '
          f'batch {batch_size}, {workers} dataloader workers, '
          f'{args.threads} threads (torch {torch.get_num_threads()}, numba '
          f'{numba.get_num_threads()}), {os.cpu_count()} CPUs, load average '
          f'{os.getloadavg()[0]:.2f}\n')
    step_med = statistics.median(phases['step'])
    print('| phase | median s | mean s | share of the median step |')
    print('|---|---:|---:|---:|')
    for name in ('data', 'preprocess', 'forward', 'backward', 'optimizer',
                 'step'):
        v = phases[name]
        med = statistics.median(v)
        print(f'| {name} | {med:.3f} | {statistics.mean(v):.3f} | '
              f'{med / step_med:.0%} |')
    if per_transform:
        print('\n| train transform | median ms per frame | frames |')
        print('|---|---:|---:|')
        for name, v in per_transform.items():
            print(f'| {name} | {statistics.median(v) * 1e3:.1f} | {len(v)} |')
    sys.stdout.flush()


if __name__ == '__main__':
    main()
