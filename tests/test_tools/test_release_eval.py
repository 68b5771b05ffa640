"""``tools/test.py`` with a checkpoint in the SSC-Priors release's layout
gives the official ``eval.py``'s IoU, mIoU and per-class IoU.

The official evaluation (astra-vision/SSC-Priors @a6690b3, run outside this
repository on CPU, fp32) scored the rule-based-weights checkpoint of
``tests/release_checkpoints.py`` on real frame 00/000000 (our SSC generator's
v1.1 voxels, GT point labels as the WaffleIron-TTA pseudo-labels):
``tests/data/ssc_priors_release/release_eval_one_frame.json`` (its confusion
matrix and printed table). ``SSCP_RELEASE_EVAL_FRAMES=8`` runs the 8 frames
(000000, 000005 of sequences 00-03) of ``release_eval_conf.npz`` instead.

The scores must match to the last voxel, and CPU float sums depend on the
intra-op thread count: the tool runs with the 2 threads it reproduces the
official confusion matrices with (torch's default on the 2-core CI machine;
with 1 thread a few voxels flip and the mIoU differs in the 7th digit),
whatever thread share the test worker has.
"""
import glob
import json
import os
import os.path as osp
import subprocess
import sys

import numpy as np
import pytest

from tests.release_checkpoints import fixture, save_release_checkpoint

REPO = osp.dirname(osp.dirname(osp.dirname(osp.abspath(__file__))))
CONFIG = osp.join(
    REPO, 'configs/semcity-ae/semcity-ae_official-sem-wi-vis-dense_1xb1-50e_'
    'semantickitti.py')
NAMES = [
    'car', 'bicycle', 'motorcycle', 'truck', 'other-vehicle', 'person',
    'bicyclist', 'motorcyclist', 'road', 'parking', 'sidewalk', 'other-ground',
    'building', 'fence', 'vegetation', 'trunk', 'terrain', 'pole',
    'traffic-sign'
]


def _scores(conf: np.ndarray):
    """IoU, mIoU, per-class IoU (%) of a conf[pred, gt] matrix, by the
    release's formulas (eval.py / common.ssc_scores)."""
    conf = conf.astype(np.float64)
    iou = conf[1:, 1:].sum() / (conf.sum() - conf[0, 0] + 1e-8) * 100
    tp = np.diag(conf)
    per_class = tp / (conf.sum(1) + conf.sum(0) - tp + 1e-15) * 100
    return iou, per_class[1:].mean(), per_class


@pytest.fixture(scope='module')
def tree(real_root, tmp_path_factory):
    from sscp_plugin.ssc_labels import make_ssc_labels
    eight = os.environ.get('SSCP_RELEASE_EVAL_FRAMES') == '8'
    root = tmp_path_factory.mktemp('release_eval')
    seqs = ['00', '01', '02', '03'] if eight else ['00']
    for seq in seqs:
        make_ssc_labels(
            real_root, [seq],
            out_root=str(root / 'kitti'),
            frames=[0, 5] if eight else [0],
            link_inputs=True,
            progress=False)
        pred = root / 'pseudo' / 'sequences' / seq / 'predictions'
        pred.mkdir(parents=True)
        for label in glob.glob(
                osp.join(real_root, 'sequences', seq, 'labels', '*.label')):
            os.symlink(label, pred / osp.basename(label))
    ckpt = save_release_checkpoint(root / 'semcity_ae_rule.pt')
    return root, seqs, ckpt, eight


@pytest.mark.slow
def test_tools_test_equals_the_official_evaluation(tree):
    root, seqs, ckpt, eight = tree
    work = root / 'work'
    cmd = [
        sys.executable,
        osp.join(REPO, 'tools', 'test.py'), CONFIG, ckpt, '--work-dir',
        str(work), '--cfg-options',
        f'test_dataloader.dataset.data_root={root / "kitti"}',
        f'test_dataloader.dataset.sequences={seqs}',
        f'test_dataloader.dataset.pseudo_label_root={root / "pseudo"}',
        'test_dataloader.num_workers=0',
        'test_dataloader.persistent_workers=False'
    ]
    env = dict(os.environ, OMP_NUM_THREADS='2', MKL_NUM_THREADS='2')
    out = subprocess.run(
        cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=1500)
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    log = out.stdout + out.stderr
    assert 'SSC-Priors release model' in log and '(strict)' in log
    (metrics_file, ) = glob.glob(str(work / '*' / '*.json'))
    with open(metrics_file) as f:
        ours = json.load(f)
    if eight:
        conf = np.load(fixture('release_eval_conf.npz'))['wi_dense']
        official = None
    else:
        with open(fixture('release_eval_one_frame.json')) as f:
            official = json.load(f)['wi_dense/00/000000']
        conf = np.asarray(official['conf'])
    iou, miou, per_class = _scores(conf)
    assert ours['IoU'] == pytest.approx(iou, rel=1e-9, abs=1e-9)
    assert ours['mIoU'] == pytest.approx(miou, rel=1e-9, abs=1e-9)
    for name, value in zip(NAMES, per_class[1:]):
        assert ours[f'IoU_{name}'] == pytest.approx(value, abs=1e-9), name
    if official is not None:  # the official printed table, digit for digit
        lines = [line.split() for line in official['table'].splitlines()]
        printed = {parts[0]: parts[1] for parts in lines if len(parts) == 2}
        assert len(printed) == 20  # empty + the 19 classes
        for name in NAMES:
            assert f'{ours[f"IoU_{name}"]:.2f}' == printed[name], name
        assert f'{ours["IoU"]:.2f}' == lines[-2][-1]
        assert f'{ours["mIoU"]:.2f}' == lines[-1][-1]
