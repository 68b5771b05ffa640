"""Weighted CE and Lovász-softmax."""
import numpy as np
import pytest
import torch

from sscp_plugin.models.losses import (LovaszSoftmaxLoss, SSCCrossEntropyLoss,
                                       lovasz_softmax, lovasz_softmax_flat,
                                       weighted_cross_entropy)


def _reference_ce(logits, target, weight, ignore=255):
    """Straightforward per-voxel weighted NLL, averaged by the weights."""
    lg = logits.double().movedim(1, -1).reshape(-1, logits.shape[1]).numpy()
    t = target.reshape(-1).numpy().astype(np.int64)
    num = den = 0.0
    for row, y in zip(lg, t):
        if y == ignore:
            continue
        logp = row - np.log(np.exp(row - row.max()).sum()) - row.max()
        num += -weight[y] * logp[y]
        den += weight[y]
    return num / den


def test_weighted_ce_matches_reference_and_ignores_255():
    g = torch.Generator().manual_seed(0)
    logits = torch.randn(2, 5, 4, 3, 2, generator=g)
    target = torch.randint(0, 5, (2, 4, 3, 2), generator=g).to(torch.uint8)
    ignored = torch.rand(2, 4, 3, 2, generator=g) < 0.4
    target[ignored] = 255
    weight = torch.tensor([0.5, 1.0, 2.0, 3.0, 0.25])
    loss = weighted_cross_entropy(logits, target, weight)
    assert float(loss) == pytest.approx(
        _reference_ce(logits, target, weight.numpy()), rel=1e-5)
    # Changing logits at ignored voxels must not change the loss.
    changed = logits.clone()
    changed.movedim(1, -1)[ignored] = 1000 * torch.randn(int(ignored.sum()), 5)
    assert float(weighted_cross_entropy(changed, target, weight)) == \
        pytest.approx(float(loss), abs=0, rel=1e-7)
    # ... while changing a non-ignored voxel does.
    changed = logits.clone()
    x = torch.nonzero(~ignored)[0].tolist()
    changed[x[0], :, x[1], x[2], x[3]] += torch.arange(5.0) * 3
    assert float(weighted_cross_entropy(changed, target, weight)) != \
        pytest.approx(float(loss))


def test_weighted_ce_all_ignored_and_bad_labels():
    logits = torch.randn(1, 3, 4, requires_grad=True)
    loss = weighted_cross_entropy(logits, torch.full((1, 4), 255))
    assert float(loss.detach()) == 0.0
    loss.backward()  # connected to the graph, no NaN
    assert torch.all(logits.grad == 0)
    with pytest.raises(ValueError, match='outside 0..2'):
        weighted_cross_entropy(logits, torch.tensor([[0, 1, 7, 255]]))
    with pytest.raises(ValueError, match='do not match'):
        weighted_cross_entropy(logits, torch.zeros(1, 5, dtype=torch.long))


def test_ce_module_weights_by_name():
    m = SSCCrossEntropyLoss('lmscnet', loss_weight=2.0)
    assert m.class_weight.shape == (20, )
    logits, target = torch.randn(1, 20, 6), torch.randint(0, 20, (1, 6))
    assert float(m(logits, target)) == pytest.approx(
        2 * _reference_ce(logits, target, m.class_weight.numpy()), rel=1e-5)


def test_lovasz_hand_computed():
    # 3 pixels, 2 classes. p(class 1) = 0.9, 0.4, 0.2; labels 1, 1, 0.
    # class 1: errors 0.1 (fg), 0.6 (fg), 0.2 (bg); sorted 0.6, 0.2, 0.1;
    #   Jaccard losses of the growing error sets: 1/2, 2/3, 3/3
    #   -> 0.6*1/2 + 0.2*(2/3-1/2) + 0.1*(1-2/3) = 11/30.
    # class 0: errors 0.1 (bg), 0.6 (bg), 0.2 (fg); sorted 0.6, 0.2, 0.1;
    #   Jaccard losses 1/2, 2/2, 3/3 -> 0.6*1/2 + 0.2*1/2 + 0 = 2/5.
    # mean = 23/60.
    p1 = torch.tensor([0.9, 0.4, 0.2])
    probs = torch.stack([1 - p1, p1], dim=1)
    labels = torch.tensor([1, 1, 0])
    assert float(lovasz_softmax_flat(probs, labels)) == \
        pytest.approx(23 / 60, abs=1e-6)
    # Only class 1 asked for -> 11/30.
    assert float(lovasz_softmax_flat(probs, labels, classes=[1])) == \
        pytest.approx(11 / 30, abs=1e-6)


def _lovasz_by_definition(probs, labels, classes='present'):
    """Lovász extension from its definition, with Python sets."""
    probs, labels = np.asarray(probs, float), np.asarray(labels)
    out = []
    for c in range(probs.shape[1]):
        fg = set(np.nonzero(labels == c)[0].tolist())
        if classes == 'present' and not fg:
            continue
        err = np.abs((labels == c).astype(float) - probs[:, c])
        order = sorted(range(len(err)), key=lambda i: -err[i])
        total, prev, mis = 0.0, 0.0, set()
        for i in order:
            mis.add(i)
            jac = len(mis) / len(fg | mis)
            total += err[i] * (jac - prev)
            prev = jac
        out.append(total)
    return float(np.mean(out)) if out else 0.0


@pytest.mark.parametrize('seed', range(4))
def test_lovasz_matches_definition(seed):
    g = torch.Generator().manual_seed(seed)
    n, c = 9, 4
    probs = torch.softmax(torch.randn(n, c, generator=g) * 2, dim=1)
    labels = torch.randint(0, c - 1, (n, ), generator=g)  # class 3 absent
    ref = _lovasz_by_definition(probs.numpy(), labels.numpy())
    assert float(lovasz_softmax_flat(probs, labels)) == \
        pytest.approx(ref, abs=1e-6)
    ref_all = _lovasz_by_definition(probs.numpy(), labels.numpy(), 'all')
    assert float(lovasz_softmax_flat(probs, labels, 'all')) == \
        pytest.approx(ref_all, abs=1e-6)


def test_lovasz_perfect_and_ignore():
    labels = torch.tensor([[0, 2, 1, 255]])
    probs = torch.zeros(1, 3, 4)
    probs[0, labels[0, :3], torch.arange(3)] = 1.0
    probs[0, :, 3] = torch.tensor([0.0, 0.0, 1.0])  # wrong, but ignored
    assert float(lovasz_softmax(probs, labels)) == pytest.approx(0, abs=1e-7)
    with pytest.raises(ValueError, match='labels outside'):
        lovasz_softmax(probs, labels, ignore_index=None)


@pytest.mark.parametrize('extra', [1, 5, 40])
def test_lovasz_unqueried_empty_equals_dense_padding(extra):
    """SemCity's dense grid: unqueried voxels = zero probs, label 0."""
    g = torch.Generator().manual_seed(extra)
    probs = torch.softmax(torch.randn(12, 5, generator=g), dim=1)
    labels = torch.randint(0, 5, (12, ), generator=g)
    pad_p = torch.cat([probs, torch.zeros(extra, 5)])
    pad_l = torch.cat([labels, torch.zeros(extra, dtype=torch.long)])
    ref = _lovasz_by_definition(pad_p.numpy(), pad_l.numpy())
    got = lovasz_softmax_flat(probs, labels, num_unqueried_empty=extra)
    assert float(got) == pytest.approx(ref, abs=1e-6)
    # Nothing queried at all: class 0 fully wrong -> 1.
    none = lovasz_softmax_flat(
        probs[:0], labels[:0], num_unqueried_empty=extra)
    assert float(none) == pytest.approx(1.0)


def test_lovasz_module_gradient():
    logits = torch.randn(2, 4, 3, 3, requires_grad=True)
    target = torch.randint(0, 4, (2, 3, 3))
    target[0, 0, 0] = 255
    loss = LovaszSoftmaxLoss()(logits, target)
    loss.backward()
    assert torch.isfinite(logits.grad).all() and logits.grad.abs().sum() > 0
    assert logits.grad[0, :, 0, 0].abs().sum() == 0  # ignored voxel
    assert 0 <= float(loss.detach()) <= 1
