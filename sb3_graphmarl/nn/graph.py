"""Dense batched graph layers for small agent graphs.

Every function and layer here works on dense adjacency tensors with arbitrary leading batch
dimensions, e.g. node features ``(B, T, N, F)`` with adjacency ``(B, T, N, N)``, so that all time
steps of all episodes of a replay batch are processed in one call. Graphs have a handful of nodes
(agents), so dense ``einsum``/``matmul`` beats sparse message passing; no torch_geometric needed.

Conventions: ``adj[..., i, j]`` is the weight of the edge along which node ``i`` receives from node
``j`` (rows are receivers); boolean ``mask[..., i, j]`` says whether ``i`` may attend to ``j``.
"""

from __future__ import annotations

from typing import Callable

import torch as th
from torch import nn
from torch.autograd.function import once_differentiable


def masked_softmax(scores: th.Tensor, mask: th.Tensor, dim: int = -1) -> th.Tensor:
    """Softmax over the allowed entries only; rows without an allowed entry become all zeros.

    Written with elementwise ops rather than ``th.softmax``, which is several times slower on CPU when
    the normalised dimension is short (a handful of agents or entities), and with its own backward pass,
    ``w * (g - sum(g * w))``, three passes where autograd would walk the forward's eight. Values and
    gradients stay finite for fully masked rows, and masked entries get neither weight nor gradient.
    Differentiable once (no gradient of the gradient).

    :param scores: attention logits
    :param mask: boolean tensor broadcastable to ``scores``, True where attending is allowed
    :param dim: the dimension to normalise over
    :return: weights that sum to one over the allowed entries of each row (zero elsewhere)
    """
    if scores.shape[dim] == 0:  # nothing to attend to (``amax`` rejects an empty dimension)
        return scores * mask
    return _MaskedSoftmax.apply(scores, mask, dim)


class _MaskedSoftmax(th.autograd.Function):
    @staticmethod
    def forward(ctx, scores: th.Tensor, mask: th.Tensor, dim: int) -> th.Tensor:
        keep = mask.to(scores.dtype)
        limits = th.finfo(scores.dtype)
        # The largest allowed score of each row (masked entries pushed to the lowest float first).
        peak = (scores + (keep - 1.0) * limits.max).amax(dim=dim, keepdim=True)
        # Allowed entries are <= 0 after the shift; masked ones are replaced by 0 before exp (they may be
        # huge) and then weighted 0.
        weights = th.where(mask, scores - peak, th.zeros((), dtype=scores.dtype, device=scores.device))
        weights = weights.exp_().mul_(keep)
        weights = weights.div_(weights.sum(dim=dim, keepdim=True).clamp_(min=limits.tiny))
        ctx.save_for_backward(weights)
        ctx.dim = dim
        return weights

    @staticmethod
    @once_differentiable
    def backward(ctx, grad: th.Tensor) -> tuple[th.Tensor, None, None]:
        (weights,) = ctx.saved_tensors
        weighted = grad * weights
        return weighted.sub_(weights * weighted.sum(dim=ctx.dim, keepdim=True)), None, None


def attention_entropy(weights: th.Tensor, mask: th.Tensor) -> th.Tensor:
    """Mean entropy (nats) of the attention rows that have at least one allowed entry.

    :param weights: ``(..., N, N)`` row-stochastic attention weights (zero where masked)
    :param mask: boolean ``(..., N, N)``, broadcastable to ``weights``
    :return: scalar tensor (0 when no row is allowed anywhere)
    """
    mask = mask.expand_as(weights)
    row_entropy = -(weights * th.log(weights.clamp_min(1e-12))).sum(-1)
    rows = mask.any(-1)
    return (row_entropy * rows).sum() / rows.sum().clamp_min(1)


def gcn_normalize(adj: th.Tensor) -> th.Tensor:
    """Symmetric degree normalisation ``D^-1/2 A D^-1/2`` with ``D_ii = sum_j A_ij``.

    The degree is the row sum of the given (weighted) adjacency; add self-loops before calling if
    Kipf & Welling's ``A + I`` is wanted. Nodes of degree zero get zero rows and columns.

    :param adj: ``(..., N, N)`` non-negative edge weights
    :return: the normalised adjacency, same shape
    """
    degree = adj.sum(-1)
    inv_sqrt = th.where(degree > 0, degree.clamp_min(1e-12).rsqrt(), th.zeros_like(degree))
    return inv_sqrt[..., :, None] * adj * inv_sqrt[..., None, :]


class BilinearAttention(nn.Module):
    """"General" (Luong) attention over a graph: ``softmax_j((W_a x_i) . x_j)``.

    The pair scorer of DICG and of GACG's agent-pair predictor.

    :param dim: node feature length
    """

    def __init__(self, dim: int) -> None:
        super().__init__()
        self.query = nn.Linear(dim, dim, bias=False)

    def scores(self, x: th.Tensor) -> th.Tensor:
        """:param x: ``(..., N, dim)`` :return: logits ``(..., N, N)``"""
        return self.query(x) @ x.transpose(-1, -2)

    def forward(self, x: th.Tensor, mask: th.Tensor) -> th.Tensor:
        """:param x: ``(..., N, dim)`` node features
        :param mask: boolean ``(..., N, N)`` allowed neighbourhoods
        :return: ``(..., N, N)`` attention weights, rows summing to one over the allowed neighbours
        """
        return masked_softmax(self.scores(x), mask)


class DenseGATv2Attention(nn.Module):
    """GATv2 ("dynamic") attention weights of Brody et al., dense and multi-head.

    ``z_ij = a^T LeakyReLU(W [x_i || x_j])``, written as ``a^T LeakyReLU(W_q x_i + W_k x_j)`` with
    ``W = [W_q | W_k]``, then ``softmax_j`` over the allowed neighbourhood. Unlike GAT, the
    non-linearity sits between ``W`` and ``a``, so the ranking of keys can depend on the query.
    Only the weights are returned: what is aggregated with them is up to the caller.

    :param in_dim: node feature length
    :param hidden_dim: per-head width of ``W``
    :param heads: number of independent attention heads
    :param negative_slope: LeakyReLU slope for negative inputs
    """

    def __init__(self, in_dim: int, hidden_dim: int, heads: int = 1, negative_slope: float = 0.2) -> None:
        super().__init__()
        if heads < 1 or hidden_dim < 1:
            raise ValueError(
                f"heads and hidden_dim must be positive, got heads={heads}, hidden_dim={hidden_dim}"
            )
        self.heads = heads
        self.hidden_dim = hidden_dim
        self.negative_slope = negative_slope
        self.query = nn.Linear(in_dim, heads * hidden_dim, bias=False)
        self.key = nn.Linear(in_dim, heads * hidden_dim, bias=False)
        self.att = nn.Parameter(th.empty(heads, hidden_dim))
        nn.init.xavier_uniform_(self.att)

    def _pair_scores(self, x: th.Tensor) -> th.Tensor:
        """Logits in ``(..., N_i, N_j, heads)`` layout, the one they are computed in."""
        q, k = self.query(x), self.key(x)  # (..., N, heads * hidden_dim)
        pair = nn.functional.leaky_relu(q[..., :, None, :] + k[..., None, :, :], self.negative_slope)
        # a_h^T over each head's slice, as one product with the block-diagonal (heads * hidden_dim, heads)
        # matrix of the a_h: on CPU far cheaper than a multiply and a sum over the short hidden_dim axis
        blocks = self.att[:, :, None] * th.eye(self.heads, dtype=self.att.dtype, device=self.att.device)[:, None, :]
        return pair @ blocks.reshape(self.heads * self.hidden_dim, self.heads)

    def scores(self, x: th.Tensor) -> th.Tensor:
        """:param x: ``(..., N, in_dim)`` :return: logits ``(..., heads, N, N)`` (query i, key j)"""
        return self._pair_scores(x).movedim(-1, -3)

    def forward(self, x: th.Tensor, mask: th.Tensor) -> th.Tensor:
        """:param x: ``(..., N, in_dim)`` node features
        :param mask: boolean ``(..., N, N)`` allowed neighbourhoods (shared by all heads)
        :return: ``(..., heads, N, N)`` attention weights
        """
        # Normalising over j in the computed layout is about twice as fast as after moving the heads; the
        # weights are then laid out head-major once, for the per-head products that read them.
        weights = masked_softmax(self._pair_scores(x), mask[..., None], dim=-2)
        return weights.movedim(-1, -3).contiguous()


class DenseGraphConv(nn.Module):
    """Graph convolution ``act(A (X W) + b)`` with a given (already normalised) adjacency.

    With ``heads > 1`` each head has its own weight matrix and its own adjacency
    ``(..., heads, N, N)``; the head outputs are concatenated.

    :param in_dim: input feature length
    :param out_dim: output length per head
    :param heads: number of heads
    :param activation: applied after the aggregation (None for none)
    :param bias: whether to add a bias after the aggregation
    """

    def __init__(
        self,
        in_dim: int,
        out_dim: int,
        heads: int = 1,
        activation: Callable[[th.Tensor], th.Tensor] | None = th.tanh,
        bias: bool = True,
    ) -> None:
        super().__init__()
        self.heads = heads
        self.out_dim = out_dim
        self.linear = nn.Linear(in_dim, heads * out_dim, bias=False)
        self.bias = nn.Parameter(th.zeros(heads * out_dim)) if bias else None
        self.activation = activation

    def forward(self, x: th.Tensor, adj: th.Tensor) -> th.Tensor:
        """:param x: ``(..., N, in_dim)``
        :param adj: ``(..., N, N)`` (one head) or ``(..., heads, N, N)``
        :return: ``(..., N, heads * out_dim)``
        """
        xw = self.linear(x)
        if adj.dim() > x.dim() and self.heads == 1:
            adj = adj.squeeze(-3)
        if adj.dim() == x.dim():
            out = adj @ xw
        else:
            xw = xw.view(*x.shape[:-1], self.heads, self.out_dim).transpose(-2, -3)  # (..., heads, N, out)
            out = (adj @ xw).transpose(-2, -3).flatten(-2)
        if self.bias is not None:
            out = out + self.bias
        return out if self.activation is None else self.activation(out)
