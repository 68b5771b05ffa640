"""Tests of ``sscp_plugin.utils.spconv_compat``: the spconv 2.3.x CPU fixes.

Every sparse layer the backbones use is checked against dense
``torch.nn.functional.conv3d`` / ``conv_transpose3d`` in float64, forward and
gradients (input features and weights).
"""
import os
import subprocess
import sys
import textwrap

import pytest
import torch
import torch.nn.functional as F

spconv = pytest.importorskip('spconv.pytorch')

from sscp_plugin.utils import spconv_compat  # noqa: E402
from sscp_plugin.utils.spconv_compat import (  # noqa: E402
    apply_spconv_cpu_fix, cpu_safe_get_current_stream,
    is_spconv_cpu_fix_applied, make_sparse_tensor, single_thread_on_cpu)

REPO = os.path.dirname(
    os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


@pytest.fixture(autouse=True, scope='module')
def _fix():
    assert apply_spconv_cpu_fix()


def _random_sparse(dims, batch, channels, density=0.3, seed=0):
    """Random sparse input: (feats leaf, int64 coords (N, 4), mask)."""
    g = torch.Generator().manual_seed(seed)
    mask = torch.rand((batch, ) + tuple(dims), generator=g) < density
    coords = mask.nonzero()
    feats = torch.randn(
        coords.shape[0], channels, generator=g, dtype=torch.float64)
    return feats.requires_grad_(True), coords, mask


def _densify(feats, coords, batch, dims):
    """Differentiable dense [B, C, *dims] tensor of ``feats`` at coords."""
    dense = feats.new_zeros((batch, ) + tuple(dims) + (feats.shape[1], ))
    dense = dense.index_put(
        (coords[:, 0], coords[:, 1], coords[:, 2], coords[:, 3]), feats)
    return dense.permute(0, 4, 1, 2, 3)


def _at(dense, coords):
    """Rows of a dense [B, C, *dims] tensor at (N, 4) coords."""
    c = coords.long()
    return dense.permute(0, 2, 3, 4, 1)[c[:, 0], c[:, 1], c[:, 2], c[:, 3]]


def _dense_weight(conv):
    # spconv 2 stores [out, k0, k1, k2, in]; conv3d wants [out, in, k0, k1, k2]
    return conv.weight.permute(0, 4, 1, 2, 3)


def _grads(*tensors):
    out = [t.grad.detach().clone() for t in tensors]
    for t in tensors:
        t.grad = None
    return out


# --------------------------------------------------------------------------
# the stream fix
# --------------------------------------------------------------------------
def test_patched_stream_returns_zero_without_cuda(monkeypatch):
    monkeypatch.setattr(torch.cuda, 'is_available', lambda: False)
    assert cpu_safe_get_current_stream() == 0


def test_patched_stream_defers_to_spconv_with_cuda(monkeypatch):
    """With CUDA available the original spconv function is called unchanged."""
    calls = []

    def fake_original():
        calls.append(1)
        return 1234

    monkeypatch.setattr(torch.cuda, 'is_available', lambda: True)
    monkeypatch.setattr(spconv_compat, '_ORIGINAL', fake_original)
    assert cpu_safe_get_current_stream() == 1234
    assert calls == [1]


def test_fix_is_installed_everywhere_and_idempotent():
    import spconv.pytorch.cppcore as cppcore
    import spconv.pytorch.ops as ops
    assert apply_spconv_cpu_fix() and apply_spconv_cpu_fix()
    assert is_spconv_cpu_fix_applied()
    assert ops.get_current_stream is cpu_safe_get_current_stream
    assert cppcore.get_current_stream is cpu_safe_get_current_stream
    # the original is remembered, not the patched function itself
    assert spconv_compat._ORIGINAL is not cpu_safe_get_current_stream
    for name in spconv_compat.SPCONV_THREAD_GUARDED_OPS:
        wrapped = getattr(ops, name)
        # wrapped exactly once even after several apply calls
        assert not getattr(wrapped.__wrapped_original__, '_sscp_cpu_fix',
                           False), name


@pytest.mark.skipif(
    torch.cuda.is_available(), reason='the failure only happens without CUDA')
def test_backward_raises_without_the_fix_and_works_with_it():
    """In a fresh interpreter: plain spconv backward fails on CPU, the fix
    makes the same script pass."""
    script = textwrap.dedent('''
        import sys, torch
        import spconv.pytorch as spconv
        if sys.argv[1] == 'fix':
            from sscp_plugin.utils.spconv_compat import apply_spconv_cpu_fix
            apply_spconv_cpu_fix()
        idx = torch.tensor([[0, 1, 1, 1], [0, 2, 2, 2]], dtype=torch.int32)
        f = torch.randn(2, 2, requires_grad=True)
        x = spconv.SparseConvTensor(f, idx, [4, 4, 4], 1)
        y = spconv.SubMConv3d(2, 3, 3, bias=False)(x)
        y.features.sum().backward()
        print('BACKWARD_OK', float(f.grad.abs().sum()) > 0)
    ''')
    env = dict(
        os.environ,
        PYTHONPATH=REPO + os.pathsep + os.environ.get('PYTHONPATH', ''))
    plain = subprocess.run([sys.executable, '-c', script, 'plain'],
                           capture_output=True,
                           text=True,
                           env=env,
                           timeout=120)
    assert plain.returncode != 0
    assert 'BACKWARD_OK' not in plain.stdout
    assert 'CUDA' in plain.stderr or 'NVIDIA' in plain.stderr
    fixed = subprocess.run([sys.executable, '-c', script, 'fix'],
                           capture_output=True,
                           text=True,
                           env=env,
                           timeout=120)
    assert fixed.returncode == 0, fixed.stderr[-2000:]
    assert 'BACKWARD_OK True' in fixed.stdout


# --------------------------------------------------------------------------
# dense equivalence, forward and backward, float64
# --------------------------------------------------------------------------
@pytest.mark.parametrize('kernel', [3, (1, 3, 3), (3, 1, 3), 1])
def test_subm_conv_matches_dense_conv3d(kernel):
    dims, batch, cin, cout = (6, 5, 7), 2, 3, 4
    feats, coords, _ = _random_sparse(dims, batch, cin, seed=1)
    ks = (kernel, ) * 3 if isinstance(kernel, int) else kernel
    pad = tuple(k // 2 for k in ks)
    conv = spconv.SubMConv3d(cin, cout, ks, padding=pad, bias=False).double()
    y = conv(make_sparse_tensor(feats, coords, dims, batch))
    # output sites = input sites, in the same order
    assert torch.equal(y.indices.long(), coords)
    g = torch.randn_like(y.features)
    (y.features * g).sum().backward()
    gf_sparse, gw_sparse = _grads(feats, conv.weight)

    dense = _densify(feats, coords, batch, dims)
    if ks != (1, 1, 1):
        w = _dense_weight(conv)
    else:  # spconv's 1x1 fast path reads the weight buffer as view(in, out)
        w = conv.weight.reshape(cin, cout).t().reshape(cout, cin, 1, 1, 1)
    ref = _at(F.conv3d(dense, w, padding=pad), coords)
    torch.testing.assert_close(y.features, ref, rtol=0, atol=1e-12)
    (ref * g).sum().backward()
    gf_dense, gw_dense = _grads(feats, conv.weight)
    torch.testing.assert_close(gf_sparse, gf_dense, rtol=0, atol=1e-12)
    torch.testing.assert_close(gw_sparse, gw_dense, rtol=0, atol=1e-12)


@pytest.mark.parametrize(
    'kernel,stride,padding',
    [
        (3, 2, 1),  # SSA-SC pooling conv
        (2, 2, 0)
    ])  # JS3C-Net U-Net downsampling
def test_sparse_conv_matches_dense_conv3d(kernel, stride, padding):
    dims, batch, cin, cout = (6, 5, 8), 2, 3, 4
    feats, coords, _ = _random_sparse(dims, batch, cin, seed=2)
    conv = spconv.SparseConv3d(
        cin, cout, kernel, stride=stride, padding=padding,
        bias=False).double()
    y = conv(make_sparse_tensor(feats, coords, dims, batch))
    dense = _densify(feats, coords, batch, dims)
    ref = F.conv3d(dense, _dense_weight(conv), stride=stride, padding=padding)
    assert tuple(y.spatial_shape) == tuple(ref.shape[2:])
    # the dense result is zero outside the sparse output sites
    torch.testing.assert_close(y.dense(), ref, rtol=0, atol=1e-12)
    g = torch.randn_like(ref)
    (y.dense() * g).sum().backward()
    gf_sparse, gw_sparse = _grads(feats, conv.weight)
    (ref * g).sum().backward()
    gf_dense, gw_dense = _grads(feats, conv.weight)
    torch.testing.assert_close(gf_sparse, gf_dense, rtol=0, atol=1e-12)
    torch.testing.assert_close(gw_sparse, gw_dense, rtol=0, atol=1e-12)


@pytest.mark.parametrize('kernel,stride,padding', [(3, 2, 1), (2, 2, 0)])
def test_sparse_inverse_conv_matches_dense_conv_transpose3d(
        kernel, stride, padding):
    dims, batch, cin, cmid = (6, 5, 7), 2, 3, 4
    feats, coords, _ = _random_sparse(dims, batch, cin, seed=3)
    down = spconv.SparseConv3d(
        cin,
        cmid,
        kernel,
        stride=stride,
        padding=padding,
        bias=False,
        indice_key='down').double()
    up = spconv.SparseInverseConv3d(
        cmid, cin, kernel, indice_key='down', bias=False).double()
    z = up(down(make_sparse_tensor(feats, coords, dims, batch)))
    # the inverse conv restores exactly the input sites
    assert torch.equal(z.indices.long(), coords)
    assert list(z.spatial_shape) == list(dims)
    g = torch.randn_like(z.features)
    (z.features * g).sum().backward()
    grads_sparse = _grads(feats, down.weight, up.weight)

    dense = _densify(feats, coords, batch, dims)
    mid = F.conv3d(dense, _dense_weight(down), stride=stride, padding=padding)
    out_pad = [
        d - ((m - 1) * stride - 2 * padding + kernel)
        for d, m in zip(dims, mid.shape[2:])
    ]
    # inverse weight [out=cin, k, k, k, in=cmid] -> transpose [in, out, k..]
    full = F.conv_transpose3d(
        mid,
        up.weight.permute(4, 0, 1, 2, 3),
        stride=stride,
        padding=padding,
        output_padding=out_pad)
    ref = _at(full, coords)
    torch.testing.assert_close(z.features, ref, rtol=0, atol=1e-12)
    (ref * g).sum().backward()
    grads_dense = _grads(feats, down.weight, up.weight)
    for a, b in zip(grads_sparse, grads_dense):
        torch.testing.assert_close(a, b, rtol=0, atol=1e-12)


def test_results_are_deterministic_with_two_threads():
    """The race of spconv's CPU scatter-add (module docstring, trap 3)."""
    old = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        dims, batch, cin, cout = (6, 5, 7), 2, 3, 4
        feats, coords, _ = _random_sparse(dims, batch, cin, seed=4)
        conv = spconv.SubMConv3d(cin, cout, 3, padding=1, bias=False).double()
        ref = _at(
            F.conv3d(
                _densify(feats, coords, batch, dims),
                _dense_weight(conv),
                padding=1), coords).detach()
        # without the guard about 1 call in 3 is wrong here; 200 calls
        # (~0.3 s) make a miss practically impossible
        for _ in range(200):
            y = conv(make_sparse_tensor(feats.detach(), coords, dims, batch))
            torch.testing.assert_close(y.features, ref, rtol=0, atol=1e-12)
        assert torch.get_num_threads() == 2  # restored after every call
    finally:
        torch.set_num_threads(old)


def test_single_thread_guard_restores_threads_on_error():
    old = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        seen = []

        def boom(t):
            seen.append(torch.get_num_threads())
            raise RuntimeError('boom')

        with pytest.raises(RuntimeError, match='boom'):
            single_thread_on_cpu(boom)(torch.zeros(1))
        assert seen == [1]
        assert torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(old)


# --------------------------------------------------------------------------
# make_sparse_tensor: the non-contiguous trap and input validation
# --------------------------------------------------------------------------
def _noncontiguous(coords):
    nc = coords.int().t().contiguous().t()
    assert not nc.is_contiguous() and torch.equal(nc, coords.int())
    return nc


def test_make_sparse_tensor_fixes_noncontiguous_indices():
    dims, batch, cin = (6, 5, 7), 2, 3
    feats, coords, _ = _random_sparse(dims, batch, cin, seed=5)
    conv = spconv.SubMConv3d(cin, 4, 3, padding=1, bias=False).double()
    ref = _at(
        F.conv3d(
            _densify(feats, coords, batch, dims),
            _dense_weight(conv),
            padding=1), coords).detach()
    for idx in (_noncontiguous(coords), coords, coords[::1].short()):
        x = make_sparse_tensor(feats.detach(), idx, dims, batch)
        assert x.indices.dtype == torch.int32 and x.indices.is_contiguous()
        torch.testing.assert_close(conv(x).features, ref, rtol=0, atol=1e-12)


def test_raw_noncontiguous_indices_are_the_trap():
    """Documents the trap the helper guards against (skips if spconv ever
    fixes it)."""
    dims, batch, cin = (6, 5, 7), 2, 3
    feats, coords, _ = _random_sparse(dims, batch, cin, seed=5)
    conv = spconv.SubMConv3d(cin, 4, 3, padding=1, bias=False).double()
    ref = _at(
        F.conv3d(
            _densify(feats, coords, batch, dims),
            _dense_weight(conv),
            padding=1), coords).detach()
    raw = spconv.SparseConvTensor(feats.detach(), _noncontiguous(coords),
                                  list(dims), batch)
    err = (conv(raw).features - ref).abs().max().item()
    if err < 1e-9:
        pytest.skip('this spconv handles non-contiguous indices correctly')
    assert err > 1e-6


@pytest.mark.parametrize('feats,idx,shape,bs,match', [
    (torch.zeros(2), torch.zeros(2, 4, dtype=torch.int64),
     (4, 4, 4), 1, 'features must be a 2-D'),
    (torch.zeros(2, 1), torch.zeros(2, 4),
     (4, 4, 4), 1, 'must be an integer tensor'),
    (torch.zeros(2, 1), torch.zeros(2, 3, dtype=torch.int64),
     (4, 4, 4), 1, 'must have 1 \\+ 3 columns'),
    (torch.zeros(3, 1), torch.zeros(2, 4, dtype=torch.int64),
     (4, 4, 4), 1, '3 feature rows but 2 index rows'),
    (torch.zeros(1, 1), torch.tensor([[0, 4, 0, 0]]),
     (4, 4, 4), 1, 'out of range'),
    (torch.zeros(1, 1), torch.tensor([[1, 0, 0, 0]]),
     (4, 4, 4), 1, 'out of range'),
    (torch.zeros(1, 1), torch.tensor([[0, -1, 0, 0]]),
     (4, 4, 4), 1, 'out of range'),
    (torch.zeros(1, 1), torch.tensor([[0, 0, 0, 0]]),
     (4, 4, 4), 0, 'batch_size must be >= 1'),
])
def test_make_sparse_tensor_rejects_bad_input(feats, idx, shape, bs, match):
    with pytest.raises(ValueError, match=match):
        make_sparse_tensor(feats, idx, shape, bs, name='probe')
