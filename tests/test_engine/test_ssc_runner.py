"""SSCRunner: strict loading by default (test / load_from / resume) with the
opt-out, release checkpoints converted on the fly and checked against the
pipeline, and every refusal in one line naming the file."""
import os
import os.path as osp
import sys

import pytest
import torch
from mmengine.config import Config

from sscp_plugin.cli import common as cli_common
from sscp_plugin.cli import test as test_cli
from sscp_plugin.engine import CheckpointMismatchError, SSCRunner
from sscp_plugin.models.semcity_ae import SemCityAE
from sscp_plugin.models.semcity_ae.release import (
    RELEASE_MODEL_OPTIONS, release_to_semcity_state_dict)
from sscp_plugin.utils import CheckpointLoadError
from tests.helpers.tool_server import run_script
from tests.helpers.toy_plugin import TOOLS
from tests.release_checkpoints import (release_checkpoint, rule_weights,
                                       save_release_checkpoint)
from tests.test_engine.release_toy import write_release_toy


@pytest.fixture(autouse=True)
def _local_rank(monkeypatch):
    monkeypatch.setenv('LOCAL_RANK', os.environ.get('LOCAL_RANK', '0'))


@pytest.fixture
def toy_dir(tmp_path, monkeypatch):
    monkeypatch.syspath_prepend(str(tmp_path))
    return tmp_path


def _runner(cfg_path, work_dir, **options) -> SSCRunner:
    cfg = Config.fromfile(cfg_path)
    cfg.work_dir = str(work_dir)
    cfg.merge_from_dict(options)
    return cli_common.build_runner(cfg)


def _converted(model) -> dict:
    return release_to_semcity_state_dict(rule_weights(), model)


def _one_line(err) -> str:
    msg = str(err.value)
    assert '\n' not in msg, msg
    return msg


# --------------------------------------------------------------------------- #
def test_the_cli_builds_an_ssc_runner(toy_dir):
    cfg = write_release_toy(toy_dir)
    assert type(_runner(cfg, toy_dir / 'a')) is SSCRunner
    # an explicit runner_type is honoured
    runner = _runner(cfg, toy_dir / 'b', runner_type='Runner')
    assert type(runner) is not SSCRunner
    args = test_cli.parse_args([cfg, 'x.pth', '--no-strict-load'])
    assert test_cli.setup_cfg(args).checkpoint_strict is False
    # without the flag the config's value (default_runtime.py: True) stays
    assert test_cli.setup_cfg(test_cli.parse_args([cfg,
                                                   'x.pth'])).checkpoint_strict


def test_config_text_is_formatted_once_per_content(toy_dir, monkeypatch):
    """Building the runner (mmengine logs, dumps and visualizes the text)
    and checkpoint saves reuse the formatted config text; a changed config
    is formatted again, and the text is mmengine's own; the caller's config
    object is left as it was."""
    calls = []
    original = Config.pretty_text.fget

    def counting(self):
        calls.append(1)
        return original(self)

    monkeypatch.setattr(Config, 'pretty_text', property(counting))
    given = Config.fromfile(write_release_toy(toy_dir))
    given.work_dir = str(toy_dir / 'a')
    runner = cli_common.build_runner(given)
    assert type(given) is Config
    assert len(calls) == 1, 'the text was formatted %d times' % len(calls)
    plain = Config(runner.cfg.to_dict(), filename=runner.cfg.filename)
    expected = plain.pretty_text
    calls.clear()
    assert runner.cfg.pretty_text == expected
    assert runner.cfg.pretty_text == expected
    assert len(calls) == 0
    runner.cfg.work_dir = str(toy_dir / 'b')  # mmengine edits it in place
    assert "work_dir='" + str(toy_dir / 'b') in runner.cfg.pretty_text.replace(
        ' ', '')
    assert len(calls) == 1
    runner.save_checkpoint(
        str(toy_dir),
        'x.pth',
        save_optimizer=False,
        save_param_scheduler=False)
    runner.save_checkpoint(
        str(toy_dir),
        'y.pth',
        save_optimizer=False,
        save_param_scheduler=False)
    assert len(calls) == 1
    saved = torch.load(str(toy_dir / 'y.pth'), weights_only=False)
    assert saved['meta']['cfg'] == runner.cfg.pretty_text


def test_test_tool_takes_a_release_checkpoint(toy_dir):
    """``tools/test.py CONFIG release.pt``: converted, priors checked
    (trained with 'waffleiron', the config's labels may be TTA ones), the
    weights loaded, the metrics computed."""
    cfg = write_release_toy(toy_dir)
    ckpt = save_release_checkpoint(toy_dir / 'wi_dense.pt')
    args = test_cli.parse_args([cfg, ckpt, '--work-dir', str(toy_dir / 'w')])
    runner = cli_common.build_runner(test_cli.setup_cfg(args))
    metrics = runner.test()
    assert 'mIoU' in metrics
    want = _converted(runner.model)
    got = runner.model.state_dict()
    assert all(torch.equal(got[k], want[k]) for k in want)


_TEST = "the config's test pipeline builds"


@pytest.mark.parametrize(
    'ckpt_kw,toy_kw,message',
    [(dict(), dict(mode='ours'), "trained with visibility='dense' (release "
      f"ray cast) but {_TEST} visibility mode='ours'"),
     (dict(), dict(semantic=False), "trained with semantics='waffleiron' but "
      f'{_TEST} no semantic prior (BuildPriorTensor(semantic=False)); it '
      "takes 'waffleiron' or 'waffleiron_tta' labels"),
     (dict(semantics='none', visibility='none'), dict(),
      f"trained with semantics='none' but {_TEST} a semantic prior "
      "(LoadPseudoLabels(source='label'), BuildPriorTensor(semantic=True))"),
     (dict(semantics='waffleiron', visibility='none'), dict(),
      f"trained with visibility='none' but {_TEST} visibility "
      "mode='release' (BuildPriorTensor(visibility=True))")])
def test_prior_mismatch_is_refused(toy_dir, ckpt_kw, toy_kw, message):
    cfg = write_release_toy(toy_dir, **toy_kw)
    ckpt = save_release_checkpoint(toy_dir / 'r.pt', **ckpt_kw)
    runner = _runner(cfg, toy_dir / 'w', load_from=ckpt)
    with pytest.raises(CheckpointMismatchError) as err:
        runner.test()
    assert _one_line(err) == f'{ckpt}: {message}'


def test_prior_mismatch_only_warns_without_strict(toy_dir):
    cfg = write_release_toy(toy_dir, mode='ours')
    ckpt = save_release_checkpoint(toy_dir / 'r.pt')
    runner = _runner(
        cfg, toy_dir / 'w', load_from=ckpt, checkpoint_strict=False)
    assert 'mIoU' in runner.test()


def test_release_coding_is_required(toy_dir):
    cfg = write_release_toy(toy_dir)
    text = open(cfg).read().replace("coding='release'", "coding='states'")
    open(cfg, 'w').write(text)
    ckpt = save_release_checkpoint(toy_dir / 'r.pt')
    with pytest.raises(CheckpointMismatchError) as err:
        _runner(cfg, toy_dir / 'w', load_from=ckpt).test()
    assert "BuildPriorTensor(coding='states')" in _one_line(err)


def _refusal(toy_dir, obj, name='bad.pth', **options) -> str:
    cfg = write_release_toy(toy_dir)
    path = str(toy_dir / name)
    if isinstance(obj, bytes):
        open(path, 'wb').write(obj)
    elif obj is not None:
        torch.save(obj, path)
    runner = _runner(cfg, toy_dir / 'w', load_from=path, **options)
    with pytest.raises(CheckpointLoadError) as err:
        runner.test()
    msg = _one_line(err)
    assert msg.startswith(path), msg
    return msg


def test_wrong_files_are_refused_in_one_line(toy_dir):
    sd = rule_weights()
    no_head = {k: v for k, v in sd.items() if 'scene_head' not in k}
    cases = [
        ({
            'net': {
                'w': torch.zeros(1)
            }
        }, "a WaffleIron checkpoint ({'net': "
         '...}, segmentor weights), not weights of SemCityAE'),
        ({
            'state_dict': {
                'conv.weight': torch.zeros(20, 1, 1, 1, 1),
                'conv.bias': torch.zeros(20)
            },
            'meta': {}
        }, 'none of its 2 keys belongs to SemCityAE'),
        (release_checkpoint(state_dict=no_head),
         'no geo_encoder.scene_head.* weights'),
        (release_checkpoint(model_config=dict(geo_feat_channels=32)),
         'trained with geo_feat_channels=32 but the model has '
         'feat_channels: 16'),
        (release_checkpoint(semantics='minkunet'),
         "config semantics='minkunet'"),
        (dict(sd), "the release network's weights without its 'config'"),
        ({
            'model': sd,
            'epoch': 3
        }, "without the 'config' entry"),
        (release_checkpoint(ema={}), 'entries it never writes'),
        ([1, 2, 3], 'not a model checkpoint'),
        (b'x' * 1000, 'truncated, corrupt or not a torch checkpoint'),
        (None, 'checkpoint file not found'),
    ]
    for i, (obj, expected) in enumerate(cases):
        msg = _refusal(toy_dir, obj, name=f'bad{i}.pth')
        assert expected in msg, (expected, msg)


def test_model_options_must_be_the_release_ones(toy_dir):
    ckpt = release_checkpoint()
    msg = _refusal(toy_dir, ckpt, **{'model.scene_head': False})
    assert "holds the release encoder's geo_encoder.scene_head.*" in msg
    msg = _refusal(toy_dir, ckpt, **{'model.query_coords': 'voxel_centre'})
    assert "query_coords='voxel_centre'" in msg


def test_a_truncated_release_file_is_refused(toy_dir):
    good = save_release_checkpoint(toy_dir / 'good.pt')
    data = open(good, 'rb').read()
    msg = _refusal(toy_dir, data[:len(data) // 2], name='cut.pt')
    assert 'truncated, corrupt' in msg


# --------------------------------------------------------------------------- #
def _mmengine_ckpt(toy_dir, extra=True, missing=True) -> str:
    model = SemCityAE(**RELEASE_MODEL_OPTIONS)
    sd = dict(model.state_dict())
    if extra:
        sd['backbone.extra.weight'] = torch.zeros(3)
    if missing:
        sd.pop('backbone.mlp.second.4.bias')
    path = str(toy_dir / 'partial.pth')
    torch.save(dict(state_dict=sd, meta=dict(epoch=1)), path)
    return path


def test_load_from_is_strict_by_default_with_opt_out(toy_dir):
    cfg = write_release_toy(toy_dir)
    path = _mmengine_ckpt(toy_dir)
    runner = _runner(cfg, toy_dir / 'w', load_from=path)
    with pytest.raises(CheckpointMismatchError) as err:
        runner.test()
    msg = _one_line(err)
    assert msg.startswith(f'{path}: does not fit SemCityAE: 1 of its keys '
                          'missing (backbone.mlp.second.4.bias), 1 '
                          'unexpected (backbone.extra.weight)')
    assert 'checkpoint_strict = False' in msg
    # training's load_from too
    with pytest.raises(CheckpointMismatchError):
        _runner(cfg, toy_dir / 'w2', load_from=path).train()
    runner = _runner(
        cfg, toy_dir / 'w3', load_from=path, checkpoint_strict=False)
    assert 'mIoU' in runner.test()
    with pytest.raises(TypeError, match='checkpoint_strict'):
        _runner(
            cfg, toy_dir / 'w4', load_from=path,
            checkpoint_strict='no').test()


def test_resume_is_strict_and_refuses_weights_only_files(toy_dir):
    cfg = write_release_toy(toy_dir)
    work = toy_dir / 'train'
    _runner(cfg, work).train()
    ckpt = str(work / 'epoch_1.pth')
    full = torch.load(ckpt, map_location='cpu', weights_only=False)
    full['state_dict']['backbone.extra.weight'] = torch.zeros(2)
    bad = str(toy_dir / 'extra.pth')
    torch.save(full, bad)
    with pytest.raises(CheckpointMismatchError, match='1 unexpected'):
        _runner(cfg, toy_dir / 'r1', resume=True, load_from=bad).train()
    runner = _runner(
        cfg,
        toy_dir / 'r2',
        resume=True,
        load_from=bad,
        checkpoint_strict=False,
        **{'train_cfg.max_epochs': 2})
    runner.train()
    assert runner.epoch == 2
    release = save_release_checkpoint(toy_dir / 'r.pt')
    with pytest.raises(CheckpointMismatchError) as err:
        _runner(cfg, toy_dir / 'r3', resume=True, load_from=release).train()
    assert _one_line(err) == (
        f'{release}: cannot resume from an SSC-Priors release checkpoint: it '
        "holds weights only, not a Runner's training state (meta, "
        "message_hub, optimizer); start from its weights with "
        f"load_from='{release}' instead")
    # ... and load_from starts a training from it
    runner = _runner(cfg, toy_dir / 'r4', load_from=release)
    runner.train()
    assert osp.isfile(toy_dir / 'r4' / 'epoch_1.pth')


def test_test_tool_exits_1_with_one_line(toy_dir):
    cfg = write_release_toy(toy_dir, mode='ours')
    ckpt = save_release_checkpoint(toy_dir / 'r.pt')
    env = dict(os.environ, OMP_NUM_THREADS='1')
    env['PYTHONPATH'] = os.pathsep.join([str(toy_dir)] + (
        [env['PYTHONPATH']] if env.get('PYTHONPATH') else []))
    env.pop('LOCAL_RANK', None)
    proc = run_script([
        sys.executable,
        osp.join(TOOLS, 'test.py'), cfg, ckpt, '--work-dir',
        str(toy_dir / 'w')
    ],
                      cwd=str(toy_dir),
                      env=env,
                      capture_output=True,
                      text=True,
                      timeout=300)
    assert proc.returncode == 1, proc.stdout[-2000:] + proc.stderr[-2000:]
    assert 'Traceback' not in proc.stderr
    last = proc.stderr.strip().splitlines()[-1]
    assert last == (f"error: {ckpt}: trained with visibility='dense' "
                    f"(release ray cast) but {_TEST} visibility mode='ours'")
