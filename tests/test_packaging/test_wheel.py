"""The package works as a wheel, installed into a fresh venv and used from a
directory outside the repository.

One module fixture builds an sdist (so MANIFEST.in is part of what is
tested) and a wheel from it (``pip wheel --no-deps --no-build-isolation``,
offline), and installs the wheel into a ``venv --system-site-packages``
(torch & co. come from the system; the system's editable install of this
same package must lose to the venv's copy). The tests then run, from a
temporary directory:

* the import check: ``sscp_plugin``/``sscp`` come from the venv, and the
  configs are packaged under ``sscp_plugin/.mim/configs``;
* the main job, tiny: ``sscp-train configs/demo/lmscnet-ss_prior_demo.py``
  (resolved to the packaged config) generating a 2 + 1 frame demo tree and
  training 2 iterations, validating on 1 frame (test_demo_run.py's tiny
  overrides, as ``--cfg-options``);
* a user config with ``custom_imports`` whose ``_base_`` is the packaged
  config, built into an mmengine Runner.

Slow (about a minute on 2 CPU cores): ``SSCP_RUN_SLOW=1`` or ``-m slow``.
"""
import glob
import os
import os.path as osp
import re
import subprocess
import sys

import pytest

from tests.helpers.tiny_demo import skip_unless_slow

pytestmark = pytest.mark.slow

REPO = osp.dirname(osp.dirname(osp.dirname(osp.abspath(__file__))))
DEMO = 'demo/lmscnet-ss_prior_demo.py'
# test_demo_run.py's tiny run: 2 train frames of batch 1 (2 iterations),
# 1 val frame, on a 2 + 1 frame demo tree of 256 rays per ring
TINY_OPTIONS = [
    'demo_data.sequences.00=2',
    'demo_data.sequences.08=1',
    'demo_data.azimuth_steps=256',
    'demo_data.progress=False',
    'train_cfg.max_epochs=1',
    'train_cfg.val_interval=1',
    'train_dataloader.batch_size=1',
    'train_dataloader.dataset.max_frames=2',
    'val_dataloader.dataset.max_frames=1',
    'test_dataloader.dataset.max_frames=1',
    'default_hooks.logger.interval=1',
    'default_hooks.checkpoint.interval=1',
]
USER_CONFIG = '''
_base_ = [{base!r}]
custom_imports = dict(imports=['sscp_plugin'], allow_failed_imports=False)
work_dir = {work_dir!r}
demo_data = None
'''
BUILD_RUNNER = '''
import sys
from mmengine.config import Config
from mmengine.runner import Runner
cfg = Config.fromfile('user_config.py')
runner = Runner.from_cfg(cfg)
print('MODEL', type(runner.model).__module__, type(runner.model).__name__)
print('PLUGIN', sys.modules['sscp_plugin'].__file__)
'''


def _env() -> dict:
    """The environment of every command: nothing points at the checkout."""
    env = dict(
        os.environ,
        OMP_NUM_THREADS='2',
        MKL_NUM_THREADS='2',
        PIP_NO_INDEX='1',
        PIP_DISABLE_PIP_VERSION_CHECK='1')
    for key in ('PYTHONPATH', 'LOCAL_RANK', 'PYTHONHOME'):
        env.pop(key, None)
    return env


def _run(argv, cwd, timeout=300) -> str:
    proc = subprocess.run([str(a) for a in argv],
                          cwd=str(cwd),
                          env=_env(),
                          capture_output=True,
                          text=True,
                          timeout=timeout)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, f'{argv} failed:\n{out[-6000:]}'
    return out


class Venv:
    """A venv with the wheel installed, a scratch directory outside the
    repository to run it in, and where its ``sscp_plugin``/``sscp`` and
    config tree are (one interpreter start: each costs ~10 s here)."""

    def __init__(self, root, cwd):
        self.root, self.cwd = str(root), cwd
        self.bin = osp.join(self.root, 'bin')
        self.python = osp.join(self.bin, 'python')

    def run(self, script, *args, timeout=300) -> str:
        return _run(
            [osp.join(self.bin, script)] + list(args),
            self.cwd,
            timeout=timeout)

    def locate(self) -> None:
        out = self.run(
            'python', '-c',
            ('import sscp, sscp_plugin; from sscp_plugin.cli import configs; '
             'print(sscp_plugin.__file__); print(sscp.__file__); '
             'print(configs.config_root())'))
        self.plugin, self.scope, self.config_root = (
            out.strip().splitlines()[-3:])


def _inside(path: str, root: str) -> bool:
    return osp.realpath(path).startswith(osp.realpath(root) + os.sep)


@pytest.fixture(scope='module')
def venv(request, tmp_path_factory):
    skip_unless_slow(request.config)
    tmp = tmp_path_factory.mktemp('wheel')
    dist = tmp / 'dist'
    # sdist first: the wheel is built from exactly what MANIFEST.in ships,
    # in a fresh unpacked tree (no stale build/ of the checkout); the
    # egg-info goes to tmp, not into the checkout
    _run([
        sys.executable, 'setup.py', '-q', 'egg_info', '--egg-base', tmp,
        'sdist', '-d', dist
    ], REPO)
    sdist, = glob.glob(str(dist / 'sscp_plugin-*.tar.gz'))
    _run([
        sys.executable, '-m', 'pip', 'wheel', '-q', '--no-deps',
        '--no-build-isolation', '-w', dist, sdist
    ], tmp)
    wheel, = glob.glob(str(dist / 'sscp_plugin-*.whl'))
    # --without-pip: the system pip (a system site-package) installs into
    # the venv it runs in, and skipping ensurepip saves ~10 s
    _run([
        sys.executable, '-m', 'venv', '--system-site-packages',
        '--without-pip', tmp / 'venv'
    ], tmp)
    env = Venv(tmp / 'venv', tmp / 'elsewhere')
    # --force-reinstall: the system's editable install has the same version;
    # pip leaves that one alone (it is outside the venv)
    _run([
        env.python, '-m', 'pip', 'install', '-q', '--no-deps',
        '--force-reinstall', wheel
    ], tmp)
    os.makedirs(env.cwd)
    assert not _inside(str(env.cwd), REPO)
    env.locate()
    return env


def test_installed_copy_wins_and_carries_the_configs(venv):
    assert _inside(venv.plugin, venv.root), venv.plugin
    assert _inside(venv.scope, venv.root), venv.scope
    root = venv.config_root
    assert root == osp.join(osp.dirname(venv.plugin), '.mim', 'configs')
    # the whole tree, structure included (configs inherit _base_ by path)
    assert osp.isfile(osp.join(root, DEMO))
    assert osp.isdir(osp.join(root, '_base_'))
    assert osp.isfile(osp.join(root, 'ssasc_prior.py'))
    printed = venv.run('sscp-config-path', DEMO).strip().splitlines()[-1]
    assert printed == osp.join(root, DEMO)


def test_sscp_train_runs_the_tiny_main_job(venv):
    out = venv.run(
        'sscp-train',
        'configs/' + DEMO,
        '--cfg-options',
        *TINY_OPTIONS,
        timeout=600)
    assert ('using the packaged config ' +
            osp.join(venv.config_root, DEMO)) in out, out[-3000:]
    work_dir = osp.join(str(venv.cwd), 'work_dirs', 'lmscnet-ss_prior_demo')
    assert osp.isfile(osp.join(work_dir, 'epoch_1.pth'))
    assert re.search(r'Epoch\(train\)\s+\[1\]\[2/2\]', out), out[-3000:]
    assert re.search(r'Epoch\(val\)[^\n]*IoU', out), out[-3000:]
    # the demo tree went to the current directory, not the checkout
    assert osp.isfile(
        osp.join(str(venv.cwd), 'data', 'sscp_demo', 'demo_meta.json'))


def test_user_config_inherits_the_packaged_config(venv):
    base = osp.join(venv.config_root, DEMO)
    with open(osp.join(str(venv.cwd), 'user_config.py'), 'w') as f:
        f.write(
            USER_CONFIG.format(base=base, work_dir=str(venv.cwd / 'user_wd')))
    with open(osp.join(str(venv.cwd), 'build_runner.py'), 'w') as f:
        f.write(BUILD_RUNNER)
    out = venv.run('python', 'build_runner.py')
    assert 'MODEL sscp_plugin.models' in out
    plugin = [ln for ln in out.splitlines() if ln.startswith('PLUGIN ')][-1]
    assert _inside(plugin.split(' ', 1)[1], venv.root), plugin
