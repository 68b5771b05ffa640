"""A seconds-long version of the main demo job for the resume, determinism
and multi-process tests.

:func:`write_tiny_config` writes a config that inherits the real
``configs/demo/lmscnet-ss_prior_demo.py`` (LMSCNet-SS, semantic + visibility
priors, RandomFlipSSC + RandomCropSSC, SSCMetric) and only shrinks it:
3 train frames, batch 1, 32 x 32 x 32 crops, 3 epochs, a checkpoint every
epoch, validation at the end on 1 full-grid frame, on a private demo tree of
3 + 3 frames with 64 x 256 rays per scan (:func:`make_demo`).

Every tool runs in a fresh interpreter with ``OMP_NUM_THREADS=1``: CPU
float results depend on the intra-op thread count, so runs that must be
bit-identical have to use the same one.
"""
import json
import os
import os.path as osp
import re
import shutil
import socket
import sys
from typing import Dict, Optional

import pytest
import torch

from tests._switches import slow_requested
from tests.helpers.toy_plugin import REPO, TOOLS, run_tool

DEMO_CFG = osp.join(REPO, 'configs', 'demo', 'lmscnet-ss_prior_demo.py')
DEMO_PARAMS = dict(sequences={'00': 3, '08': 3}, azimuth_steps=256)
TOOL_ENV = dict(OMP_NUM_THREADS='1', MKL_NUM_THREADS='1')

TINY = '''
_base_ = [{base!r}]
root = {root!r}
demo_data = dict(root=root, sequences={sequences!r},
                 azimuth_steps={azimuth_steps}, progress=False)
crop_size = (32, 32, 32)
max_epochs = {max_epochs}
train_cfg = dict(max_epochs=max_epochs, val_interval=max_epochs)
param_scheduler = [dict(type='ExponentialLR', gamma=0.98, by_epoch=True,
                        begin=0, end=max_epochs)]
default_hooks = dict(logger=dict(interval=1),
                     checkpoint=dict(interval=1, max_keep_ckpts=-1,
                                     save_best=None))
train_dataloader = dict(batch_size=1, dataset=dict(
    data_root=root, pseudo_label_root=root, max_frames={train_frames},
    post_pipeline=[dict(type='RandomCropSSC', crop_size=crop_size),
                   dict(type='PackSSCInputs', keys=('prior', ))]))
val_dataloader = dict(dataset=dict(data_root=root, pseudo_label_root=root,
                                   max_frames={val_frames}{val_post}))
test_dataloader = dict(dataset=dict(data_root=root, pseudo_label_root=root,
                                    max_frames={val_frames}))
'''

_METRIC_LINE = re.compile(r'Epoch\((?:val|test)\)[^\n]*?(IoU: [^\n]*)')
_PAIR = re.compile(r'(\S+): (\S+)')
_TIMING = ('data_time', 'time', 'eta')


def skip_unless_slow(config) -> None:
    """The repository's convention for long tests: run them with
    ``SSCP_RUN_SLOW=1``, ``-m slow`` or on a CUDA machine, else skip."""
    if slow_requested(config) or torch.cuda.is_available():
        return
    pytest.skip('several real demo trainings in subprocesses; run with '
                '-m slow or SSCP_RUN_SLOW=1')


def make_demo(root) -> str:
    """Generate the private demo tree (the parameters the config asks for, so
    the tools find it up to date)."""
    from sscp_plugin.demo import ensure_demo_data
    return ensure_demo_data(str(root), progress=False, **DEMO_PARAMS)


#: The validation frames' crop (the test split stays full-grid): a full
#: 256 x 256 x 32 LMSCNet-SS forward is ~8 s on one thread, this one ~0.6 s.
VAL_CROP = (64, 64, 32)
_VAL_POST = ''',
    post_pipeline=[dict(type='RandomCropSSC', crop_size={crop!r},
                        max_ignored_fraction=0.9),
                   dict(type='PackSSCInputs', keys=('prior', ))]'''


def write_tiny_config(path,
                      root: str,
                      max_epochs: int = 3,
                      train_frames: int = 3,
                      val_frames: int = 1,
                      extra: str = '',
                      val_crop: Optional[tuple] = VAL_CROP) -> str:
    """Write the tiny demo config to ``path``; return the path.

    ``val_crop``: validate on one random crop of that size per frame
    (:data:`VAL_CROP`; drawn after the epoch's seeded training crops, so
    two runs of one seed validate on the same voxels), or ``None`` for the
    full grid.
    """
    text = TINY.format(
        base=DEMO_CFG,
        root=str(root),
        max_epochs=max_epochs,
        train_frames=train_frames,
        val_frames=val_frames,
        val_post=_VAL_POST.format(crop=tuple(val_crop)) if val_crop else '',
        **DEMO_PARAMS) + extra
    with open(path, 'w') as f:
        f.write(text)
    return str(path)


#: The shared reference run (:func:`shared_reference`): kill-anywhere's
#: setting, where a lost checkpoint is the only one -- validation and
#: ``save_best`` every epoch on two metrics with opposite rules (one of them
#: improves in epoch 2, so a best file is replaced), ``max_keep_ckpts=1``,
#: and the file-event tracer of ``tests/test_engine/kill_points.py``
#: (active only with ``$SSCP_KILL_DIR``).
REFERENCE_EPOCHS = 2
REFERENCE_EXTRA = '''
train_cfg = dict(max_epochs=max_epochs, val_interval=1)
default_hooks = dict(
    logger=dict(interval=1),
    checkpoint=dict(type={hook!r}, interval=1, max_keep_ckpts=1,
                    save_best=['mIoU', 'IoU'], rule=['greater', 'less']))
custom_imports = dict(
    imports=['sscp_plugin', 'tests.test_engine.kill_points'],
    allow_failed_imports=False)
'''


def reference_config(path,
                     root: str,
                     hook: str = 'AtomicCheckpointHook') -> str:
    """Write the reference run's config (with checkpoint hook ``hook``)."""
    return write_tiny_config(
        path,
        root,
        max_epochs=REFERENCE_EPOCHS,
        extra=REFERENCE_EXTRA.format(hook=hook))


def reference_env(cwd, work_dir=None, trace=None) -> dict:
    """The environment of a reference-config run: ``cwd`` and the repository
    on PYTHONPATH (the tracer is a test module); with ``work_dir`` the
    tracer watches it, with ``trace`` it logs every event there."""
    env = dict(
        PYTHONPATH=os.pathsep.join([str(cwd), REPO] +
                                   ([os.environ['PYTHONPATH']] if os.environ.
                                    get('PYTHONPATH') else [])))
    if work_dir is not None:
        env['SSCP_KILL_DIR'] = str(work_dir)
    if trace is not None:
        env['SSCP_KILL_TRACE'] = str(trace)
    return env


def shared_reference(base) -> dict:
    """The test run's one uninterrupted tiny training, traced.

    The first process that asks builds it under ``base`` (the test run's
    shared temp dir: every xdist worker sees it) while holding a lock; the
    others wait and read it. Callers must not write into it.

    Returns:
        dict: ``root`` (demo tree), ``cfg``, ``work_dir`` (its checkpoints:
        ``epoch_2.pth``, best files), ``trace`` (the file events), ``out``
        (the tool's output).
    """
    from sscp_plugin.fileio.locks import exclusive_lock
    base = osp.join(str(base), 'tiny_reference')
    manifest = osp.join(base, 'reference.json')
    with exclusive_lock(base + '.lock'):
        if not osp.isfile(manifest):
            shutil.rmtree(base, ignore_errors=True)
            os.makedirs(base)
            root = make_demo(osp.join(base, 'demo'))
            cfg = reference_config(osp.join(base, 'tiny_reference.py'), root)
            work = osp.join(base, 'work')
            trace = osp.join(base, 'trace.tsv')
            out = tool(['train.py', cfg, '--work-dir', work],
                       base,
                       env=reference_env(base, work, trace))
            with open(osp.join(base, 'out.txt'), 'w') as f:
                f.write(out)
            info = dict(root=root, cfg=cfg, work_dir=work, trace=trace)
            with open(manifest + '.tmp', 'w') as f:
                json.dump(info, f)
            os.replace(manifest + '.tmp', manifest)
    with open(manifest) as f:
        info = json.load(f)
    with open(osp.join(base, 'out.txt')) as f:
        info['out'] = f.read()
    return info


def tool(command, cwd, timeout: int = 600, env: Optional[dict] = None) -> str:
    """Run a tools/ script single-threaded (see the module docstring), with
    ``cwd`` on PYTHONPATH; return its output (the test fails on rc != 0)."""
    return run_tool(
        command,
        cwd,
        str(cwd),
        timeout=timeout,
        env=dict(TOOL_ENV, **(env or {})))


def tool_argv(script: str, *args: str):
    """``[python, tools/<script>, *args]`` for ``subprocess.Popen``."""
    return [sys.executable, osp.join(TOOLS, script)] + list(args)


def tool_env(cwd) -> dict:
    """The environment :func:`tool` uses, for ``subprocess.Popen``."""
    env = dict(os.environ, **TOOL_ENV)
    env.pop('LOCAL_RANK', None)
    env['PYTHONPATH'] = os.pathsep.join(
        [str(cwd)] + ([env['PYTHONPATH']] if env.get('PYTHONPATH') else []))
    return env


def final_metrics(out: str) -> Dict[str, str]:
    """The metric values of the last ``Epoch(val)``/``Epoch(test)`` summary
    line, as printed (strings, timing fields dropped)."""
    lines = _METRIC_LINE.findall(out)
    assert lines, 'no metrics line in the output:\n' + out[-3000:]
    return {k: v for k, v in _PAIR.findall(lines[-1]) if k not in _TIMING}


def train_losses(out: str) -> Dict[str, str]:
    """``{'[epoch][iter/n]': loss}`` of every logged train iteration."""
    return dict(
        re.findall(
            r'Epoch\(train\)\s+(\[\d+\]\[\s*\d+/\d+\])'
            r'[^\n]*?\bloss: (\S+)', out))


def load_checkpoint(path) -> dict:
    """A Runner checkpoint of our own (trusted file)."""
    return torch.load(str(path), map_location='cpu', weights_only=False)


def differing_tensors(a: dict, b: dict) -> list:
    """Names of the entries of two state dicts that are not equal: tensors
    by ``torch.equal`` (bit-exact values, same shape and dtype), other values
    by ``==``; a name present in only one of them counts as differing."""

    def same(x, y):
        if isinstance(x, torch.Tensor) or isinstance(y, torch.Tensor):
            return (isinstance(x, torch.Tensor)
                    and isinstance(y, torch.Tensor) and x.dtype == y.dtype
                    and torch.equal(x, y))
        return x == y

    names = sorted(set(a) | set(b), key=str)
    return [
        k for k in names if k not in a or k not in b or not same(a[k], b[k])
    ]


def free_port() -> int:
    """A TCP port that is free now (for torchrun's rendezvous)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]
