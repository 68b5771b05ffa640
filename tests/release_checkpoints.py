"""Release-layout checkpoints for the tests, rebuilt from stored fixtures.

``tests/data/ssc_priors_release/`` holds what the official SSC-Priors code
(astra-vision/SSC-Priors @a6690b3, run outside this repository on CPU, fp32)
wrote: ``release_state_dict.json`` (its state-dict keys, shapes and
parameter count), ``release_logits.npz`` (logits at 512 voxels of real frame
00/000000 for the rule-based and the seed-0 weights) and
``release_train_step.json`` (one training step on that frame).
"""
import json
import math
import os.path as osp
from collections import OrderedDict

import numpy as np
import torch

FIXTURES = osp.join(
    osp.dirname(osp.abspath(__file__)), 'data', 'ssc_priors_release')
#: The release network's options, as its checkpoints store them.
MODEL_CONFIG = dict(
    num_class=20,
    geo_feat_channels=16,
    feat_channel_up=64,
    mlp_hidden_channels=256,
    mlp_hidden_layers=4,
    padding_mode='replicate',
    z_down=False,
    pos=True)


def fixture(name: str) -> str:
    """Path of a stored fixture file."""
    return osp.join(FIXTURES, name)


def official_layout() -> dict:
    """``release_state_dict.json``: ``keys`` [[name, shape]], ``num_params``.
    """
    with open(fixture('release_state_dict.json')) as f:
        return json.load(f)


def rule_weights(keys=None) -> OrderedDict:
    """The fixtures' rule-based weights for the official key list.

    Key ``i`` in sorted order gets ``randn`` from seed ``20261223 + i``,
    divided by ``sqrt(prod(shape[1:]))`` when 2-D or more, else times 0.1.
    """
    keys = keys if keys is not None else official_layout()['keys']
    shapes = {name: tuple(shape) for name, shape in keys}
    out = OrderedDict()
    rank = {name: i for i, name in enumerate(sorted(shapes))}
    for name, shape in shapes.items():
        g = torch.Generator().manual_seed(20261223 + rank[name])
        w = torch.randn(shape, generator=g, dtype=torch.float32)
        out[name] = (
            w / math.sqrt(math.prod(shape[1:])) if w.dim() >= 2 else 0.1 * w)
    return out


def release_checkpoint(semantics: str = 'waffleiron',
                       visibility: str = 'dense',
                       epoch: int = 7,
                       state_dict=None,
                       model_config=None,
                       **extra) -> dict:
    """A checkpoint in the release's layout (``common.make_checkpoint``)."""
    ckpt = dict(
        model=rule_weights() if state_dict is None else state_dict,
        epoch=epoch,
        config=dict(
            model=dict(MODEL_CONFIG if model_config is None else model_config),
            semantics=semantics,
            visibility=visibility))
    ckpt.update(extra)
    return ckpt


def save_release_checkpoint(path, **kwargs) -> str:
    """Write :func:`release_checkpoint` to ``path``; return it as a str."""
    torch.save(release_checkpoint(**kwargs), str(path))
    return str(path)


def logits_fixture() -> dict:
    """``release_logits.npz`` as a dict of arrays."""
    with np.load(fixture('release_logits.npz')) as data:
        return {k: data[k] for k in data.files}


def train_step_fixture() -> dict:
    """``release_train_step.json``."""
    with open(fixture('release_train_step.json')) as f:
        return json.load(f)


def real_release_prior(real_root: str,
                       seq: str = '00',
                       frame: str = '000000') -> np.ndarray:
    """The release input of a real scan, GT point labels standing in for
    WaffleIron's, dense visibility: state ids uint8 ``[256, 256, 32]``
    (0 empty, 1..19, 20 = the release's 255), through the registered
    transforms as a release config runs them."""
    from mmengine.registry import init_default_scope

    from sscp_plugin.registry import TRANSFORMS
    init_default_scope('sscp')
    base = osp.join(real_root, 'sequences', seq)
    results = dict(
        lidar_path=osp.join(base, 'velodyne', f'{frame}.bin'),
        pts_semantic_mask_path=osp.join(base, 'labels', f'{frame}.label'),
        token=f'{seq}/{frame}')
    for step in (dict(type='sscp.LoadLidarScan'),
                 dict(type='sscp.LoadPseudoLabels', source='gt'),
                 dict(
                     type='sscp.RaycastVisibility', delta=0.2, mode='release'),
                 dict(
                     type='sscp.BuildPriorTensor',
                     semantic=True,
                     visibility=True,
                     coding='release')):
        results = TRANSFORMS.build(step)(results)
    return np.asarray(results['prior'])


def real_release_target(real_root: str,
                        seq: str = '00',
                        frame: int = 0) -> np.ndarray:
    """The release's training target of a real frame: our SSC generator's
    v1.1 voxels (as the fixtures' tree was built), then the release's
    ``load_ground_truth`` rules: ids the learning map sends to 0 become
    255 (id 0 stays empty), invalid voxels 255. uint8 ``[256, 256, 32]``."""
    from sscp_plugin.core.label_map import SEMANTIC_KITTI
    from sscp_plugin.ssc_labels.generator import ScanSequence, voxelize_frame
    files = voxelize_frame(ScanSequence(real_root, seq), frame).files('v1.1')
    raw = files['label'].astype(np.int64)
    target = SEMANTIC_KITTI.raw_to_train(raw).astype(np.int64)
    target[(target == 0) & (raw != 0)] = 255
    target[files['invalid'].astype(bool)] = 255
    return target.astype(np.uint8).reshape(256, 256, 32)
