"""Small shared builders for the model tests (reduced grids)."""

import pytest
import torch
from mmengine.dataset import pseudo_collate

from sscp_plugin.structures import SSCDataSample
from tests._switches import slow_requested


def make_batch(dims, num_states, n=2, seed=0, with_gt=True, occ_frac=0.15):
    """A pseudo-collated batch like the pipeline's, with random content."""
    g = torch.Generator().manual_seed(seed)
    frames = []
    for i in range(n):
        prior = torch.randint(0, num_states, dims, generator=g)
        sample = SSCDataSample(
            metainfo=dict(
                num_states=num_states,
                token=f'08/{i:06d}',
                sequence='08',
                frame_id=f'{i:06d}'))
        if with_gt:
            occ = torch.rand(dims, generator=g) < occ_frac
            gt = torch.where(occ, torch.randint(1, 20, dims, generator=g), 0)
            gt[torch.rand(dims, generator=g) < 0.1] = 255
            sample.gt_ssc = gt.to(torch.uint8)
        frames.append(
            dict(
                inputs=dict(prior=prior.to(torch.uint8)), data_samples=sample))
    return pseudo_collate(frames)


def run_slow(request) -> None:
    """Skip unless asked for (``-m slow`` or ``SSCP_RUN_SLOW=1``)."""
    if not slow_requested(request.config):
        pytest.skip('slow (full resolution); run with -m slow')


def n_params(module) -> int:
    return sum(p.numel() for p in module.parameters())
