"""WaffleIron's point embedding: a per-point term plus a k-NN term.

:class:`PointEmbedding` is the official ``waffleiron/embedding.py``
(valeoai/WaffleIron, Apache-2.0) with the same attribute names (``norm``,
``conv1``, ``conv2.{0..4}``, ``final``), so its state dict loads unchanged.
"""
from typing import Optional

import torch
import torch.nn as nn

__all__ = ['PointEmbedding']


class PointEmbedding(nn.Module):
    """Point tokens from input features and k-NN differences.

    The point term is the batch-normalised input features through a 1x1
    conv; the neighbourhood term takes, for the ``K`` nearest neighbours
    (the first index of each list is the point itself and is left out), the
    differences "neighbour minus centre" of the normalised features through
    BN2d -> 1x1 conv -> BN2d -> ReLU -> 1x1 conv and max-pools them over the
    neighbours. A last 1x1 conv mixes the two concatenated terms.

    Args:
        in_channels: Number of input features per point (5 for
            SemanticKITTI: intensity, x, y, z, radius).
        out_channels: Token width ``F`` of the backbone.
        eval_chunk: Outside training, the neighbourhood term is computed
            for at most this many points at a time (it is a per-point max,
            so the result is unchanged); this bounds the ``F x N x K``
            intermediate on full scans. None processes all points at once.
            In training mode all points always go through together, since
            the BN2d statistics are taken over the whole batch.
    """

    def __init__(self,
                 in_channels: int,
                 out_channels: int,
                 eval_chunk: Optional[int] = 32768) -> None:
        super().__init__()
        self.in_channels = int(in_channels)
        self.out_channels = int(out_channels)
        self.eval_chunk = eval_chunk
        self.norms_folded = False
        self.norm = nn.BatchNorm1d(in_channels)
        self.conv1 = nn.Conv1d(in_channels, out_channels, 1)
        # indices 0..4 must stay as they are: they are the checkpoint keys
        self.conv2 = nn.Sequential(
            nn.BatchNorm2d(in_channels),
            nn.Conv2d(in_channels, out_channels, 1, bias=False),
            nn.BatchNorm2d(out_channels),
            nn.ReLU(inplace=True),
            nn.Conv2d(out_channels, out_channels, 1, bias=False),
        )
        self.final = nn.Conv1d(2 * out_channels, out_channels, 1)

    def _neighbourhood(self, x: torch.Tensor, neighbors: torch.Tensor,
                       start: int) -> torch.Tensor:
        """Max-pooled embedding of neighbour differences.

        Args:
            x: Normalised features ``[B, C, N]``.
            neighbors: Neighbour indices ``[B, K, M]`` (centre excluded) of
                the points ``start .. start + M - 1``, indexing the ``N``
                points of ``x``.
            start: Index of the first of those points.

        Returns:
            ``[B, F, M]`` neighbourhood term.
        """
        b, c, _ = x.shape
        k, m = neighbors.shape[1:]
        # one gather for all neighbours, laid out [B, C, M, K] like the
        # official stack of per-neighbour gathers
        flat = neighbors.transpose(1, 2).reshape(b, 1, m * k)
        gathered = torch.gather(x, 2, flat.expand(-1, c, -1)).view(b, c, m, k)
        diff = gathered - x[:, :, start:start + m, None]
        return self.conv2(diff).max(dim=-1)[0]

    def forward(self, x: torch.Tensor,
                neighbors: torch.Tensor) -> torch.Tensor:
        """Embed the points.

        Args:
            x: Input features ``[B, C_in, N]``.
            neighbors: ``[B, K + 1, N]`` indices of each point's nearest
                neighbours, the point itself first (as a k-d tree query of
                the points against themselves returns them).

        Returns:
            Tokens ``[B, F, N]``.
        """
        x = self.norm(x)
        point_term = self.conv1(x)
        neigh = neighbors[:, 1:]  # the first neighbour is the point itself
        n = x.shape[2]
        chunk = self.eval_chunk
        if self.training or chunk is None or n <= chunk:
            neigh_term = self._neighbourhood(x, neigh, 0)
        else:
            neigh_term = torch.cat([
                self._neighbourhood(x, neigh[:, :, s:s + chunk], s)
                for s in range(0, n, chunk)
            ],
                                   dim=2)
        return self.final(torch.cat((point_term, neigh_term), dim=1))

    @torch.no_grad()
    def fold_norms(self) -> None:
        """Fold the batch norms into the convolutions (inference only).

        With running statistics, ``norm`` is an affine map ``a * x + c``.
        The point term absorbs it into ``conv1``. The neighbourhood term
        sees differences of normalised features, ``a * (x_j - x_i)``, in
        which ``c`` cancels; so ``a``, the first BN2d and the BN2d after
        the first conv all fold into that conv, which gains a bias. Same
        arithmetic as the official ``Embedding.compress``; afterwards the
        module takes raw features and its state dict no longer has the
        official keys (load checkpoints before folding).
        """
        if self.norms_folded:
            return
        a1, c1 = _bn_affine(self.norm)
        self.conv1.bias.add_(self.conv1.weight[:, :, 0] @ c1)
        self.conv1.weight.mul_(a1[None, :, None])
        self.norm = nn.Identity()

        a2, c2 = _bn_affine(self.conv2[0])
        a3, c3 = _bn_affine(self.conv2[2])
        w = self.conv2[1].weight[:, :, 0, 0]  # [F, C_in]
        fused = nn.Conv2d(self.in_channels, self.out_channels, 1, bias=True)
        fused = fused.to(device=w.device, dtype=w.dtype)
        weight = a3[:, None] * w * (a1 * a2)[None, :]
        fused.weight.copy_(weight[:, :, None, None])
        fused.bias.copy_(a3 * (w @ c2) + c3)
        self.conv2 = nn.Sequential(fused, nn.ReLU(inplace=True), self.conv2[4])
        self.norms_folded = True


def _bn_affine(bn: nn.modules.batchnorm._BatchNorm) -> tuple:
    """``(a, c)`` such that ``bn(x) == a * x + c`` in eval mode."""
    a = bn.weight / torch.sqrt(bn.running_var + bn.eps)
    return a, bn.bias - a * bn.running_mean
