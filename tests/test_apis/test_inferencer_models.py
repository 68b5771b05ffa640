""":class:`SSCInferencer` with the released SSC-Priors checkpoints and with a
WaffleIron segmentor labelling scans in line."""
import os.path as osp

import numpy as np
import pytest
import torch

from tests.helpers.toy_plugin import REPO
from tests.release_checkpoints import rule_weights, save_release_checkpoint
from tests.test_apis.test_infer_cli import raw_labels, street

OFFICIAL = osp.join(
    REPO, 'configs', 'semcity-ae',
    'semcity-ae_official-sem-wi-vis-dense_1xb1-50e_semantickitti.py')
VIS_ONLY = osp.join(REPO, 'configs', 'semcity-ae',
                    'semcity-ae_official-vis-dense_1xb1-50e_semantickitti.py')
LMSCNET = osp.join(REPO, 'configs', 'demo', 'lmscnet-ss_prior_demo.py')
TINY_WI = osp.join(REPO, 'configs', 'waffleiron', 'waffleiron-tiny_demo.py')


def test_release_checkpoint_loads_converted(tmp_path):
    from sscp_plugin.apis import SSCInferencer
    path = save_release_checkpoint(tmp_path / 'release.pt')
    inf = SSCInferencer(OFFICIAL, path, device='cpu')
    ours = [
        v for v in inf.model.state_dict().values() if v.is_floating_point()
    ]
    assert sum(v.numel() for v in ours) == 824_468  # the release network
    # every released tensor is in the model, unchanged (matched by value,
    # whatever the renaming)
    for key, value in rule_weights().items():
        assert any(v.shape == value.shape and torch.equal(v, value)
                   for v in ours), key


def test_release_checkpoint_of_other_priors_is_refused(tmp_path):
    from sscp_plugin.apis import SSCInferencer
    from sscp_plugin.utils import CheckpointLoadError
    path = save_release_checkpoint(tmp_path / 'release.pt')  # sem + vis
    with pytest.raises(CheckpointLoadError) as e:
        SSCInferencer(VIS_ONLY, path, device='cpu')
    msg = str(e.value)
    assert path in msg and "semantics='waffleiron'" in msg


@pytest.mark.parametrize('tta', [1, 2])
def test_segmentor_labels_the_scan_in_line(tta, tmp_path):
    from sscp_plugin.apis import SSCInferencer, list_scans
    pts = street()
    np.save(tmp_path / 's.npy', pts)
    torch.manual_seed(0)
    inf = SSCInferencer(
        LMSCNET, None, device='cpu', segmentor=(TINY_WI, None), tta=tta)
    got = inf.prepare(list_scans(str(tmp_path / 's.npy'))[0])
    # the segmentor's votes, not a label file (there is none next to it)
    from sscp_plugin.models.waffleiron.tta import tta_predict
    vote = tta_predict(
        inf.pipeline[[n for n, _ in inf.pipeline
                      ].index('LoadPseudoLabels')][1].segmentor,
        pts,
        num_votes=tta,
        seed=0 if tta > 1 else None)
    # the prior voted from those labels: every voxel's class is one of
    # the labels the segmentor gave the points inside it
    classes = set(np.unique(got['prior'][got['prior'] < 19]).tolist())
    assert classes <= set((np.unique(vote.labels) - 1).tolist())
    assert inf.timings['segment'][-1] > 0


def test_segmentor_needs_a_semantic_config():
    from sscp_plugin.apis import SSCInferencer
    vis = osp.join(REPO, 'configs', 'demo', 'lmscnet-ss_vis_demo.py')
    with pytest.raises(ValueError, match='no semantic prior'):
        SSCInferencer(vis, None, device='cpu', segmentor=(TINY_WI, None))


def test_labels_next_to_scan_feed_the_prior(tmp_path):
    from sscp_plugin.apis import SSCInferencer, list_scans
    pts = street()
    np.save(tmp_path / 's.npy', pts)
    raw_labels(pts).tofile(tmp_path / 's.label')
    inf = SSCInferencer(LMSCNET, None, device='cpu')
    got = inf.prepare(list_scans(str(tmp_path / 's.npy'))[0])
    # road (train 9 -> state 8) and car (train 1 -> state 0) voted in
    assert {0, 8} <= set(np.unique(got['prior']).tolist())
