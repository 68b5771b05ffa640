"""Shared builders of the JS3C-Net tests (reduced grids)."""
import torch

from .._helpers import make_point_frames, random_points, small_point_grid

__all__ = ['small_grid', 'random_points', 'make_frames', 'decoder_input']


def small_grid(dims=(32, 32, 16), z_offset=0):
    return small_point_grid(dims, z_offset)


def make_frames(grid, num_states, n=2, seed=0, z_offset=None, n_points=500):
    """Pipeline-like batch; points reach 1 m beyond the grid."""
    return make_point_frames(
        grid, num_states, n, seed, z_offset, n_points, margin=1.0)


def decoder_input(net, *args):
    seen = {}
    decoder = net.backbone.decoder if hasattr(net, 'backbone') \
        else net.decoder
    h = decoder.register_forward_pre_hook(
        lambda m, a: seen.__setitem__('x', a[0].detach()))
    try:
        with torch.no_grad():
            out = net(*args)
    finally:
        h.remove()
    return seen['x'], out
