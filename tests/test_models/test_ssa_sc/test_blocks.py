"""SSA-SC's sparse 3D blocks compute what the original computes.

The original (spconv 1.x) gives all four SubM convs of a block one
``indice_key``; the rulebook is built for the kernel of the block's first
conv and reused by the others without a kernel check, so a context block is
four 1x3x3 convs and a res block four 3x1x3 convs, each conv followed by
LeakyReLU then BatchNorm. The reference below is written with dense
``F.conv3d`` (a SubM conv = a dense conv read at the active sites, inputs
zero elsewhere) and ``F.batch_norm``; nothing of the block's code is reused.
"""
import pytest
import torch
import torch.nn.functional as F

spconv = pytest.importorskip('spconv.pytorch')

# isort: off
from sscp_plugin.models.ssa_sc.backbone import (  # noqa: E402
    AsymmetricSparseEncoder, SparseResBlock, SparseResContextBlock)
from sscp_plugin.utils.spconv_compat import make_sparse_tensor  # noqa: E402
# isort: on

DIMS, CIN, COUT = (6, 5, 7), 3, 4


def random_input(seed=0):
    g = torch.Generator().manual_seed(seed)
    mask = torch.rand((1, ) + DIMS, generator=g) < 0.35
    coords = mask.nonzero()
    feats = torch.randn(coords.shape[0], CIN, generator=g, dtype=torch.float64)
    return feats, coords


def dense(feats, coords):
    out = feats.new_zeros((1, ) + DIMS + (feats.shape[1], ))
    out[coords[:, 0], coords[:, 1], coords[:, 2], coords[:, 3]] = feats
    return out.permute(0, 4, 1, 2, 3)


def rows_at(x, coords):
    c = coords.long()
    return x.permute(0, 2, 3, 4, 1)[c[:, 0], c[:, 1], c[:, 2], c[:, 3]]


def randomise_norms(block, seed=1):
    """BN in eval mode with non-trivial statistics: the order then matters."""
    g = torch.Generator().manual_seed(seed)
    for m in block.modules():
        if isinstance(m, torch.nn.BatchNorm1d):
            n = m.num_features
            m.running_mean.copy_(torch.rand(n, generator=g) * 2 - 1)
            m.running_var.copy_(torch.rand(n, generator=g) + 0.5)
            m.weight.data.copy_(torch.rand(n, generator=g) + 0.5)
            m.bias.data.copy_(torch.rand(n, generator=g) - 0.5)
    return block.eval()


def ref_unit(feats, coords, unit, kernel):
    """SubM conv (dense conv at the active sites) → LeakyReLU → BN."""
    w = unit.conv.weight.permute(0, 4, 1, 2, 3)  # spconv 2: [out, k.., in]
    assert tuple(w.shape[2:]) == kernel
    y = rows_at(
        F.conv3d(dense(feats, coords), w, padding=[k // 2 for k in kernel]),
        coords)
    y = F.leaky_relu(y, 0.01)
    bn = unit.bn
    return F.batch_norm(y, bn.running_mean, bn.running_var, bn.weight, bn.bias,
                        False, 0.0, bn.eps)


def ref_block(block, feats, coords, kernel):
    s = ref_unit(
        ref_unit(feats, coords, block.short1, kernel), coords, block.short2,
        kernel)
    r = ref_unit(
        ref_unit(feats, coords, block.res1, kernel), coords, block.res2,
        kernel)
    return r + s


def subm_convs(block):
    return [m for m in block.modules() if isinstance(m, spconv.SubMConv3d)]


@pytest.mark.parametrize('cls, kernel', [(SparseResContextBlock, (1, 3, 3)),
                                         (SparseResBlock, (3, 1, 3))])
def test_block_computes_the_originals_shared_rulebook(cls, kernel):
    torch.manual_seed(0)
    block = randomise_norms(cls(CIN, COUT, level=0).double())
    convs = subm_convs(block)
    assert [tuple(c.kernel_size) for c in convs] == [kernel] * 4
    assert len({c.indice_key for c in convs}) == 1  # one rulebook per block
    feats, coords = random_input()
    x = make_sparse_tensor(feats, coords, DIMS, 1)
    with torch.no_grad():
        out = block(x)
        ref = ref_block(block, feats, coords, kernel)
        if cls is SparseResBlock:  # + the stride-2 conv, read at its sites
            w = block.pool.weight.permute(0, 4, 1, 2, 3)
            ref = rows_at(
                F.conv3d(dense(ref, coords), w, stride=2, padding=1),
                out.indices)
        else:
            assert torch.equal(out.indices.long(), coords)
    torch.testing.assert_close(out.features, ref, rtol=0, atol=1e-10)


def test_bn_before_act_would_be_caught():
    """The reference distinguishes the orders (a guard for the test)."""
    torch.manual_seed(0)
    block = randomise_norms(SparseResContextBlock(CIN, COUT).double())
    feats, coords = random_input()
    unit, kernel = block.short1, (1, 3, 3)
    w = unit.conv.weight.permute(0, 4, 1, 2, 3)
    y = rows_at(F.conv3d(dense(feats, coords), w, padding=(0, 1, 1)), coords)
    bn = unit.bn
    swapped = F.leaky_relu(
        F.batch_norm(y, bn.running_mean, bn.running_var, bn.weight, bn.bias,
                     False, 0.0, bn.eps), 0.01)
    with torch.no_grad():
        assert not torch.allclose(
            ref_unit(feats, coords, unit, kernel), swapped)


def test_encoder_runs_with_one_rulebook_per_block():
    """Context block (1x3x3) and first res block (3x1x3) share the input
    resolution: their rulebooks need keys of their own."""
    enc = AsymmetricSparseEncoder(CIN, 4, 3).double().eval()
    keys = [{c.indice_key
             for c in subm_convs(b)} for b in [enc.context, *enc.downs]]
    assert all(len(k) == 1 for k in keys)
    assert len(set.union(*keys)) == 4
    feats, coords = random_input()
    with torch.no_grad():
        ctx, downs = enc(make_sparse_tensor(feats, coords, DIMS, 1))
    assert ctx.features.shape == (coords.shape[0], 4)
    assert [d.features.shape[1] for d in downs] == [8, 16, 32]


def test_asymmetric_kernels_on_request_same_parameter_count():
    shared = AsymmetricSparseEncoder(32, 16, 3)
    asym = AsymmetricSparseEncoder(32, 16, 3, shared_rulebook=False)
    n = [sum(p.numel() for p in m.parameters()) for m in (shared, asym)]
    assert n == [1176960, 1176960]
    ctx = [tuple(c.kernel_size) for c in subm_convs(asym.context)]
    res = [tuple(c.kernel_size) for c in subm_convs(asym.downs[0])]
    # as the code is written: short1, short2, res1, res2
    assert ctx == [(1, 3, 3), (3, 1, 3), (3, 1, 3), (1, 3, 3)]
    assert res == [(3, 1, 3), (1, 3, 3), (1, 3, 3), (3, 1, 3)]
    keys = {c.indice_key for c in subm_convs(asym.context)}
    assert len(keys) == 2  # spconv 2 needs one key per kernel shape
    _, coords = random_input()
    with torch.no_grad():  # runs: spconv 2 refuses one key across kernels
        ctx_out, downs = asym.eval()(
            make_sparse_tensor(
                torch.randn(coords.shape[0], 32), coords, DIMS, 1))
    assert ctx_out.features.shape == (coords.shape[0], 16)
    assert len(downs) == 3
