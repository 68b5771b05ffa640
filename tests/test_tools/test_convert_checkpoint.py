"""tools/convert_checkpoint.py: a released SSC-Priors ``.pt`` → an mmengine
checkpoint of SemCityAE (strict, atomic, meta recorded), and the refusals."""
import hashlib
import os
import os.path as osp
import sys

import pytest
import torch
from mmengine.config import Config

from sscp_plugin.cli import common as cli_common
from sscp_plugin.engine import CheckpointMismatchError
from sscp_plugin.models.semcity_ae import SemCityAE
from sscp_plugin.models.semcity_ae.release import (
    RELEASE_MODEL_OPTIONS, release_to_semcity_state_dict)
from tests.helpers.tool_server import run_script
from tests.helpers.toy_plugin import TOOLS, load_tool
from tests.release_checkpoints import (release_checkpoint, rule_weights,
                                       save_release_checkpoint)
from tests.test_engine.release_toy import write_release_toy


@pytest.fixture(scope='module')
def tool():
    return load_tool('convert_checkpoint')


def _sha256(path) -> str:
    with open(path, 'rb') as f:
        return hashlib.sha256(f.read()).hexdigest()


def test_converts_with_meta(tool, tmp_path, capsys):
    src = save_release_checkpoint(
        tmp_path / 'last.pt',
        epoch=50,
        optimizer={'state': {}},
        scheduler={},
        global_step=9,
        best_miou=0.3)
    dst = str(tmp_path / 'out' / 'semcity_ae.pth')
    assert tool.main([src, dst]) == 0
    assert 'epoch 50' in capsys.readouterr().out
    assert os.listdir(osp.dirname(dst)) == ['semcity_ae.pth']  # no temp
    ckpt = torch.load(dst, map_location='cpu', weights_only=True)
    assert sorted(ckpt) == ['meta', 'state_dict']
    meta = ckpt['meta']['ssc_priors_release']
    assert (meta['epoch'], meta['semantics'], meta['visibility'],
            meta['source'], meta['source_sha256']) == (50, 'waffleiron',
                                                       'dense', 'last.pt',
                                                       _sha256(src))
    model = SemCityAE(**RELEASE_MODEL_OPTIONS)
    model.load_state_dict(ckpt['state_dict'], strict=True)
    want = release_to_semcity_state_dict(rule_weights(), model)
    assert all(torch.equal(ckpt['state_dict'][k], want[k]) for k in want)


def test_with_a_config_and_refusals(tool, tmp_path, monkeypatch, capsys):
    monkeypatch.syspath_prepend(str(tmp_path))
    good = write_release_toy(tmp_path)
    ours = write_release_toy(tmp_path, mode='ours', name='ours.py')
    src = save_release_checkpoint(tmp_path / 'r.pt')
    dst = str(tmp_path / 'c.pth')
    assert tool.main([src, dst, '--config', good]) == 0
    capsys.readouterr()
    before = _sha256(dst)
    bad_head = str(tmp_path / 'nohead.pt')
    torch.save(
        release_checkpoint(state_dict={
            k: v
            for k, v in rule_weights().items() if 'scene_head' not in k
        }), bad_head)
    torch.save({'net': {'w': torch.zeros(1)}}, str(tmp_path / 'wi.pth'))
    open(tmp_path / 'cut.pt', 'wb').write(open(src, 'rb').read()[:5000])
    cases = [
        ([src, dst, '--config', ours],
         f"{src}: trained with visibility='dense' (release ray cast) but the "
         "config's test pipeline builds visibility mode='ours'"),
        ([bad_head, dst], f'{bad_head}: no geo_encoder.scene_head.* weights'),
        ([str(tmp_path / 'wi.pth'), dst], 'not an SSC-Priors release '
         'checkpoint (waffleiron layout'),
        ([str(tmp_path / 'cut.pt'), dst], 'truncated, corrupt'),
        ([str(tmp_path / 'none.pt'), dst], 'checkpoint file not found'),
    ]
    for argv, expected in cases:
        assert tool.main(argv) == 1
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and err.startswith('error: ')
        assert expected in err, (expected, err)
        assert _sha256(dst) == before  # a refusal writes nothing


def test_a_converted_file_is_checked_like_the_release(tmp_path, monkeypatch):
    """The meta the tool records makes the Runner check the priors and the
    model options of a converted file too."""
    from sscp_plugin.engine import convert_release_checkpoint
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setenv('LOCAL_RANK', '0')
    dst = str(tmp_path / 'c.pth')
    convert_release_checkpoint(save_release_checkpoint(tmp_path / 'r.pt'), dst)
    for name, opts, expected in (('ours.py', {},
                                  "builds visibility mode='ours'"), ('q.py', {
                                      'model.query_coords':
                                      'voxel_centre'
                                  }, "query_coords='voxel_centre'")):
        cfg = Config.fromfile(
            write_release_toy(
                tmp_path,
                mode='ours' if name == 'ours.py' else 'release',
                name=name))
        cfg.merge_from_dict(
            dict(work_dir=str(tmp_path / f'w_{name}'), load_from=dst, **opts))
        with pytest.raises(CheckpointMismatchError, match=expected):
            cli_common.build_runner(cfg).test()


def test_script_exit_status(tmp_path):
    src = str(tmp_path / 'x.pt')
    torch.save({'state_dict': {}, 'meta': {}}, src)
    proc = run_script([
        sys.executable,
        osp.join(TOOLS, 'convert_checkpoint.py'), src,
        str(tmp_path / 'y.pth')
    ],
                      capture_output=True,
                      text=True,
                      timeout=300)
    assert proc.returncode == 1
    assert proc.stderr.strip() == (
        f'error: {src}: not an SSC-Priors release checkpoint (mmengine '
        "layout: a dict with keys ['meta', 'state_dict']); expected "
        "{'model', 'epoch', 'config'}")
