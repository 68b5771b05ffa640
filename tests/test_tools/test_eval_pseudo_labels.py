"""tools/eval_pseudo_labels.py on a tiny generated demo tree.

The demo generator computes the mIoU of its emulated segmentor itself (over
the classes present in the GT, stored in demo_meta.json); the tool's
``mIoU (present)`` and per-class IoUs must agree with that independent
computation.
"""
import importlib.util
import json
import os
import os.path as osp
import shutil
import sys

import pytest

from tests.helpers.tool_server import run_script

REPO = osp.dirname(osp.dirname(osp.dirname(osp.abspath(__file__))))
TOOL = osp.join(REPO, 'tools', 'eval_pseudo_labels.py')


@pytest.fixture(scope='module')
def tool():
    spec = importlib.util.spec_from_file_location('sscp_tools_eval_pseudo',
                                                  TOOL)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope='module')
def demo(tmp_path_factory):
    from sscp_plugin.demo import ensure_demo_data
    root = str(tmp_path_factory.mktemp('pseudo_demo') / 'demo')
    ensure_demo_data(
        root, sequences={'08': 2}, azimuth_steps=256, progress=False)
    with open(osp.join(root, 'demo_meta.json')) as f:
        meta = json.load(f)
    return root, meta['stats']['segmentor']


def test_demo_val_matches_generator(tool, demo, tmp_path, capsys):
    root, seg = demo
    out = str(tmp_path / 'res.json')
    rc = tool.main(
        [root, root, '--split', 'val', '--out', out, '--no-progress'])
    assert rc == 0
    text = capsys.readouterr().out
    assert '| mIoU (present)' in text and f'wrote {out}' in text
    with open(out) as f:
        res = json.load(f)
    m = res['metrics']
    assert m['mIoU_present'] / 100 == pytest.approx(
        seg['miou_per_sequence']['08'], abs=2e-6)
    for name, iou in seg['class_iou'].items():
        if iou is None:  # absent from the GT of this tiny demo
            assert name in res['absent_classes']
        else:
            assert m[f'IoU_{name}'] / 100 == pytest.approx(iou, abs=2e-6)
    assert res['num_frames'] == 2 and res['sequences'] == ['08']
    assert len(res['confusion_matrix']) == 20
    assert not [f for f in os.listdir(tmp_path) if f.endswith('.tmp')]


def test_missing_prediction_exit_code_and_allow_missing(
        tool, demo, tmp_path, capsys):
    root, _ = demo
    preds = str(tmp_path / 'preds')
    shutil.copytree(
        osp.join(root, 'sequences', '08', 'predictions'),
        osp.join(preds, 'sequences', '08', 'predictions'))
    os.remove(
        osp.join(preds, 'sequences', '08', 'predictions', '000005.label'))
    assert tool.main([root, preds, '--no-progress']) == 2
    err = capsys.readouterr().err
    assert 'predictions/000005.label' in err and '--allow-missing' in err
    assert tool.main([root, preds, '--allow-missing', '--no-progress']) == 0
    assert '1 frames without predictions skipped' in capsys.readouterr().out


def test_point_count_mismatch_exit_code(tool, demo, tmp_path, capsys):
    root, _ = demo
    preds = str(tmp_path / 'preds')
    src = osp.join(root, 'sequences', '08', 'predictions')
    dst = osp.join(preds, 'sequences', '08', 'predictions')
    shutil.copytree(src, dst)
    with open(osp.join(dst, '000000.label'), 'r+b') as f:
        f.truncate(4 * 100)
    assert tool.main([root, preds, '--no-progress']) == 2
    err = capsys.readouterr().err
    assert '000000.label: 100 predicted labels' in err


def test_cli_subprocess_ssc_frames(demo):
    root, seg = demo
    res = run_script([
        sys.executable, TOOL, root, root, '--sequences', '8', '--frames',
        'ssc', '--no-progress'
    ],
                     timeout=300)
    assert res.returncode == 0, res.stderr
    line = next(ln for ln in res.stdout.splitlines()
                if ln.startswith('| mIoU (present)'))
    assert float(line.split('|')[2]) == pytest.approx(
        100 * seg['miou_per_sequence']['08'], abs=0.006)


def test_real_sample_gt_vs_gt(tool, real_root, capsys):
    rc = tool.main([
        real_root, real_root, '--sequences', '00', '--pred-pattern',
        'sequences/{seq}/labels/{frame}.label', '--no-progress'
    ])
    assert rc == 0
    out = capsys.readouterr().out
    line = next(ln for ln in out.splitlines()
                if ln.startswith('| mIoU (present)'))
    assert '100.00' in line and '10 frames' in out


def test_main_job_demo_tree(tool, tmp_path, request):
    """The demo tree of the main job's config: its emulated segmentor hits
    the point mIoU the generator recorded (70 % overall by design).

    Uses the repo's ``data/sscp_demo`` when the main job generated it, else
    (slow switch on) generates the same tree under ``tmp_path``."""
    from mmengine.config import Config

    from sscp_plugin.cli.demo_data import prepare_demo_data
    from .._switches import slow_requested
    root = osp.join(REPO, 'data', 'sscp_demo')
    if not osp.isfile(osp.join(root, 'demo_meta.json')):
        if not slow_requested(request.config):
            pytest.skip('slow (generates the demo tree); run with -m slow '
                        'or SSCP_RUN_SLOW=1')
        cfg = Config.fromfile(
            osp.join(REPO, 'configs', 'demo', 'lmscnet-ss_prior_demo.py'))
        root = str(tmp_path / 'sscp_demo')
        cfg.demo_data = dict(cfg.demo_data, root=root)
        prepare_demo_data(cfg)
    meta_path = osp.join(root, 'demo_meta.json')
    with open(meta_path) as f:
        seg = json.load(f)['stats']['segmentor']
    out = str(tmp_path / 'r.json')
    assert tool.main(
        [root, root, '--split', 'trainval', '--out', out,
         '--no-progress']) == 0
    with open(out) as f:
        m = json.load(f)['metrics']
    assert m['mIoU_present'] / 100 == pytest.approx(seg['miou'], abs=2e-6)
