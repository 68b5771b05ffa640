"""LMSCNet-SS and SSA-SC start from the originals' initialisation.

Both originals call ``model.weights_init()`` before training from scratch:
every ``nn.Conv2d`` gets ``nn.init.kaiming_uniform_`` weights (a = 0,
fan-in, gain sqrt(2): U(-b, b) with b = sqrt(6 / fan_in)) and zero biases;
nothing else is touched. Here the model is built and initialised by
mmengine's Runner exactly as ``tools/train.py`` does (``Runner.train()`` →
``_init_model_weights()`` → ``model.init_weights()``); a hook stops the run
at ``before_train``, after the initialisation, and reads the weights.
"""
import math
import os.path as osp

import pytest
import torch.nn as nn
from mmengine.config import Config
from mmengine.hooks import Hook
from mmengine.runner import Runner

import sscp_plugin  # noqa: F401

REPO = osp.dirname(osp.dirname(osp.dirname(osp.abspath(__file__))))


class _Stop(Exception):
    pass


class _StopBeforeTrain(Hook):

    def before_train(self, runner):
        raise _Stop


def init_by_runner(config, tmp_path, **model_options):
    cfg = Config.fromfile(osp.join(REPO, 'configs', config))
    model = cfg.model.to_dict()
    model.update(model_options)
    runner = Runner(
        model=model,
        work_dir=str(tmp_path),
        train_dataloader=dict(
            dataset=[0],  # never read: the run stops before the first step
            sampler=dict(type='DefaultSampler', shuffle=False),
            batch_size=1,
            collate_fn=dict(type='default_collate')),
        train_cfg=dict(by_epoch=True, max_epochs=1),
        optim_wrapper=dict(optimizer=dict(type='Adam', lr=1e-3)),
        default_scope='sscp',
        default_hooks=dict(logger=None, checkpoint=None),
        randomness=dict(seed=0))
    runner.register_hook(_StopBeforeTrain())
    with pytest.raises(_Stop):
        runner.train()
    return runner.model


def kaiming_bound(conv):
    return math.sqrt(6.0 / (conv.weight[0].numel()))


def check_original_init(model):
    convs = [m for m in model.modules() if type(m) is nn.Conv2d]
    assert convs
    for conv in convs:
        b = kaiming_bound(conv)
        w = conv.weight.detach()
        assert w.abs().max() <= b
        if w.numel() >= 2000:  # the sample tells the distribution apart
            assert w.abs().max() > 0.95 * b
            # U(-b, b) has std b / sqrt(3); PyTorch's default (a = sqrt(5))
            # has a third of the bound
            assert abs(w.std().item() / (b / math.sqrt(3)) - 1) < 0.06
        assert conv.bias is not None and not conv.bias.detach().any()
    return convs


def test_lmscnet_ss_starts_from_the_original_init(tmp_path):
    model = init_by_runner(
        'lmscnet-ss/lmscnet-ss_sem-witta-vis_1xb4-80e_semantickitti.py',
        tmp_path)
    assert sum(p.numel() for p in model.parameters()) == 532364
    assert len(check_original_init(model)) == 14
    # not re-initialised, as in the original: transposed and 3D convs keep
    # PyTorch's default (bound 1 / sqrt(fan_in), non-zero biases)
    for m in model.modules():
        if isinstance(m, (nn.ConvTranspose2d, nn.Conv3d)):
            fan_in = m.weight[0].numel() if isinstance(
                m, nn.Conv3d) else m.weight[:, 0].numel()
            assert m.weight.abs().max() <= 1.0001 / math.sqrt(fan_in)
            if m.bias is not None:
                assert m.bias.detach().any()


def test_lmscnet_ss_baseline_parameter_count_and_init(tmp_path):
    model = init_by_runner(
        'lmscnet-ss/lmscnet-ss_baseline_1xb4-80e_semantickitti.py', tmp_path)
    assert sum(p.numel() for p in model.parameters()) == 348044
    check_original_init(model)


def test_init_cfg_dict_keeps_pytorch_defaults(tmp_path):
    model = init_by_runner(
        'lmscnet-ss/lmscnet-ss_vis_1xb4-80e_semantickitti.py',
        tmp_path,
        init_cfg=dict())
    first = model.backbone.enc1[0]
    assert first.bias.detach().any()  # PyTorch's default bias init
    assert first.weight.abs().max() <= 1.0001 / math.sqrt(
        first.weight[0].numel())


@pytest.mark.parametrize('config, unet_params', [
    ('ssa-sc/ssa-sc_baseline_1xb2-80e_semantickitti.py', 26860928),
    ('ssa-sc/ssa-sc_sem-witta-vis_1xb2-80e_semantickitti.py', 27230848),
])
def test_ssa_sc_starts_from_the_original_init(tmp_path, config, unet_params):
    pytest.importorskip('spconv.pytorch')
    model = init_by_runner(config, tmp_path)
    unet = model.backbone.unet
    assert sum(p.numel() for p in unet.parameters()) == unet_params
    convs = check_original_init(model)
    # every Conv2d of the model is the BEV U-Net's
    assert {id(c)
            for c in convs
            } == {id(m)
                  for m in unet.modules() if type(m) is nn.Conv2d}
