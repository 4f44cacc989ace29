"""Building blocks of GACG's group-aware Gaussian coordination graph (dense, batched over time).

Shapes follow the coordination-module layout: observations ``(B, T, N, d)``, graphs
``(B, T, N, N)``, group memberships ``(B, T, N, m)`` (one-hot rows, zero rows for dead agents).
"""

from __future__ import annotations

import torch as th
from torch import nn

NORM_DIMS = {"graph": (-2, -1), "batch": (0, -2, -1)}
"""Reduction dimensions of a min-max normalisation of ``(B, T, N, N)`` tensors: per graph, or
(``batch``) over all episodes of the batch at each time step, as the released GACG code does."""


def full_window(alive: th.Tensor, window: int) -> th.Tensor:
    """Which steps have ``window`` previous steps in the same episode.

    Index 0 of the time axis is taken as the episode start; in addition a step in which no agent
    is alive counts as absent, so a caller acting step by step may left-pad a short history with
    all-dead rows.

    :param alive: ``(B, T, N)`` bool
    :param window: the trajectory window length ``l``
    :return: ``(B, T)`` bool, True where steps ``t-l .. t-1`` are all present
    """
    present = alive.any(-1).to(th.int32)
    counts = nn.functional.pad(present.cumsum(1), (1, 0))  # counts[:, t] = present steps before t
    steps = th.arange(alive.shape[1], device=alive.device)
    previous = counts[:, steps] - counts[:, (steps - window).clamp_min(0)]
    return (steps >= window) & (previous == window)


class GroupDivider(nn.Module):
    """GACG's group divider: an MLP on each agent's flattened window of its previous observations.

    ``logits_t = MLP([o_{t-l}, ..., o_{t-1}])`` (time-major flattening, current step excluded; steps
    before the start of the tensor are zeros). The first layer is a plain ``Linear(l * d, hidden)``
    but is never applied to a materialised ``(B, T, N, l * d)`` window tensor: see
    :meth:`window_features`.

    :param obs_dim: observation length d
    :param window: window length l
    :param n_groups: number of groups m
    :param hidden_dim: hidden width
    """

    def __init__(self, obs_dim: int, window: int, n_groups: int, hidden_dim: int) -> None:
        super().__init__()
        self.obs_dim = obs_dim
        self.window = window
        self.hidden = nn.Linear(window * obs_dim, hidden_dim)
        self.out = nn.Linear(hidden_dim, n_groups)

    def window_features(self, obs: th.Tensor) -> th.Tensor:
        """The first (linear) layer on every step's window: ``(B, T, N, hidden)``.

        Without gradient: one product of every observation with all ``l`` weight blocks, then ``l``
        shifted sums (the fastest forward). With gradient: a causal 1-D convolution over time,
        whose backward pass is far cheaper than that of the shifted sums.
        """
        B, T, N, d = obs.shape
        hidden_dim = self.hidden.out_features
        weight = self.hidden.weight.view(hidden_dim, self.window, d)
        if th.is_grad_enabled() and (self.hidden.weight.requires_grad or obs.requires_grad):
            series = nn.functional.pad(obs.permute(0, 2, 3, 1).reshape(B * N, d, T), (self.window, 0))
            features = nn.functional.conv1d(series, weight.transpose(1, 2).contiguous(), self.hidden.bias)
            return features[..., :T].view(B, N, hidden_dim, T).permute(0, 3, 1, 2)
        projected = (obs @ weight.permute(2, 1, 0).reshape(d, -1)).view(B, T, N, self.window, hidden_dim)
        features = self.hidden.bias.expand(B, T, N, hidden_dim).clone()
        for k in range(self.window):  # step t takes o_{t-l+k} through weight block k
            lag = self.window - k
            if lag < T:
                features[:, lag:] += projected[:, : T - lag, :, k]
        return features

    def forward(self, obs: th.Tensor) -> th.Tensor:
        """:param obs: ``(B, T, N, d)`` :return: group logits ``(B, T, N, m)``"""
        return self.out(th.relu(self.window_features(obs)))

    def on_steps(self, obs: th.Tensor, steps: th.Tensor) -> th.Tensor:
        """The group logits of the steps ``steps`` marks, packed: ``forward(obs)[steps]`` at every marked
        step whose window's steps are all marked (without a full window, a step's groups go unused, and
        its window here sums the marked steps only). Without gradient the first layer is computed on the
        marked steps alone, each window's sum gathered from their packed rows, so the padding of a batch
        costs nothing.

        :param obs: ``(B, T, N, d)``
        :param steps: ``(B, T)`` bool
        :return: ``(S, N, m)``, S the number of marked steps
        """
        if th.is_grad_enabled() and (self.hidden.weight.requires_grad or obs.requires_grad):
            return self.forward(obs)[steps]
        n_steps, n_agents, d = obs.shape[1], obs.shape[2], obs.shape[3]
        hidden_dim = self.hidden.out_features
        marked = obs[steps]  # (S, N, d)
        # Every marked step through every weight block at once: (l, S, N, hidden), block k first, so
        # that each window's terms are gathered as narrow projected rows rather than as observations.
        blocks = self.hidden.weight.view(hidden_dim, self.window, d).permute(2, 1, 0).reshape(d, -1)
        projected = (marked @ blocks).view(-1, n_agents, self.window, hidden_dim)
        projected = projected.permute(2, 0, 1, 3).contiguous()
        row = (steps.flatten().cumsum(0) - 1).view(steps.shape).masked_fill(~steps, -1)  # packed row of a step
        features = self.hidden.bias.expand(marked.shape[0], n_agents, hidden_dim).clone()
        for k in range(self.window):  # step t takes o_{t-l+k} through weight block k
            lag = self.window - k
            if lag >= n_steps:
                continue
            previous = nn.functional.pad(row[:, : n_steps - lag], (lag, 0), value=-1)[steps]
            has_previous = previous >= 0
            terms = projected[k].index_select(0, previous[has_previous])
            features.index_add_(0, has_previous.nonzero().squeeze(1), terms)
        return self.out(th.relu(features))

    def last_step(self, obs: th.Tensor) -> th.Tensor:
        """The group logits of the final step only: ``forward(obs)[:, -1:]`` at the cost of one step.

        :param obs: ``(B, T, N, d)`` :return: ``(B, 1, N, m)``
        """
        window = obs[:, max(0, obs.shape[1] - 1 - self.window) : obs.shape[1] - 1]
        missing = self.window - window.shape[1]  # steps before the start of the tensor count as zeros
        if missing:
            window = nn.functional.pad(window, (0, 0, 0, 0, missing, 0))
        flat = window.permute(0, 2, 1, 3).flatten(2)  # (B, N, l * d), time-major like the Linear's input
        return self.out(th.relu(self.hidden(flat))).unsqueeze(1)


def one_hot_groups(logits: th.Tensor) -> th.Tensor:
    """Hard group memberships ``one_hot(argmax(logits))`` (no gradient)."""
    return nn.functional.one_hot(logits.argmax(-1), logits.shape[-1]).to(logits.dtype)


def straight_through_groups(logits: th.Tensor, temperature: float, stochastic: bool) -> th.Tensor:
    """Hard one-hot memberships in the forward pass, Gumbel-softmax gradient in the backward pass.

    :param logits: ``(..., m)`` group logits
    :param temperature: softmax temperature of the relaxation
    :param stochastic: add Gumbel noise (False: relax around the plain argmax)
    """
    if stochastic:
        uniform = th.rand_like(logits).clamp(1e-10, 1.0 - 1e-7)
        logits = logits - th.log(-th.log(uniform))
    soft = th.softmax(logits / temperature, dim=-1)
    return one_hot_groups(soft.detach()) - soft.detach() + soft


def masked_minmax(
    x: th.Tensor, mask: th.Tensor, scope: str, degenerate: th.Tensor | float, steps: th.Tensor | None = None
) -> th.Tensor:
    """Min-max normalise ``x`` to [0, 1] using only the entries where ``mask`` is True.

    :param x: ``(B, T, N, N)``, or with ``steps`` the graphs of those steps only, ``(S, 1, N, N)``
    :param mask: boolean, same shape
    :param scope: ``"graph"`` (per graph) or ``"batch"`` (all graphs of a time step together)
    :param degenerate: value used where the masked entries of a scope are all equal (or absent)
    :param steps: ``(B, T)`` bool, S of them True: ``x`` holds the graphs of these steps in row-major
        order (the batch scope then still groups them by time step)
    :return: the normalised tensor (entries outside ``mask`` are not meaningful)
    """
    low = th.where(mask, x, th.full_like(x, float("inf")))
    high = th.where(mask, x, th.full_like(x, float("-inf")))
    if steps is None or scope == "graph":
        dims = NORM_DIMS[scope]
        low, high = low.amin(dims, keepdim=True), high.amax(dims, keepdim=True)
    else:
        low = _batch_extreme(low.amin((-2, -1)), steps, "amin")
        high = _batch_extreme(high.amax((-2, -1)), steps, "amax")
    spread = high - low
    ok = th.isfinite(spread) & (spread > 1e-12)
    spread = th.where(ok, spread, th.ones_like(spread))
    low = th.where(ok, low, th.zeros_like(low))
    degenerate = th.as_tensor(degenerate, dtype=x.dtype, device=x.device)
    return th.where(ok, (x - low) / spread, degenerate)


def _batch_extreme(values: th.Tensor, steps: th.Tensor, reduce: str) -> th.Tensor:
    """The min or max over the batch at each time step of per-graph values ``(S, 1)`` of the ``steps``,
    returned per graph as ``(S, 1, 1, 1)``."""
    empty = float("inf") if reduce == "amin" else float("-inf")
    episode, step = steps.nonzero(as_tuple=True)
    full = values.new_full(steps.shape, empty).index_put((episode, step), values[:, 0])
    per_step = full.amin(0) if reduce == "amin" else full.amax(0)  # (T,)
    return per_step[step].view(-1, 1, 1, 1)


def group_covariance(
    groups: th.Tensor, pair_mask: th.Tensor, jitter: float, scope: str, steps: th.Tensor | None = None
) -> th.Tensor:
    """GACG's edge covariance from group memberships.

    ``S_ij = [g_i = g_j]`` among alive agents, ``C = S S^T + jitter * I`` (``(S S^T)_jk`` is the size
    of the common group of j and k, 0 across groups), then min-max normalised over the alive
    entries. With all alive agents in one group the normalisation gives exactly ``I``. Rows and
    columns of dead agents are set to the identity, so ``C`` is always positive definite.

    :param groups: ``(B, T, N, m)`` memberships (zero rows for dead agents)
    :param pair_mask: ``(B, T, N, N)`` bool, both agents alive
    :param jitter: the diagonal term keeping ``C`` non-singular
    :param scope: normalisation scope, ``"graph"`` or ``"batch"``
    :param steps: the graphs are those of these steps only (see :func:`masked_minmax`)
    :return: ``(B, T, N, N)`` covariance shared by every row of edge weights of a graph
    """
    eye = th.eye(groups.shape[-2], dtype=groups.dtype, device=groups.device)
    same = (groups @ groups.transpose(-1, -2)) * pair_mask
    cov = masked_minmax(same @ same.transpose(-1, -2) + jitter * eye, pair_mask, scope, eye, steps)
    return th.where(pair_mask, cov, eye)


def cholesky_factor(cov: th.Tensor, jitter: float = 1e-5) -> th.Tensor:
    """Batched lower Cholesky factor; adds ``jitter * I`` only if some matrix fails in float precision."""
    factor, info = th.linalg.cholesky_ex(cov)
    if bool((info > 0).any()):
        factor = th.linalg.cholesky(cov + jitter * th.eye(cov.shape[-1], dtype=cov.dtype, device=cov.device))
    return factor


def gaussian_edges(mean: th.Tensor, cov_factor: th.Tensor, noise: th.Tensor) -> th.Tensor:
    """Edge weights with every row ``i`` distributed as ``N(mean_i, L L^T)``.

    One Cholesky factor per graph serves all its rows (``A = mean + Z L^T``), instead of one
    factorisation per row as a ``MultivariateNormal`` with a repeated covariance would do.

    :param mean: ``(..., N, N)`` edge means
    :param cov_factor: ``(..., N, N)`` lower Cholesky factor ``L`` of the shared covariance
    :param noise: ``(..., N, N)`` standard normal draws (zeros give the mean)
    """
    return mean + noise @ cov_factor.transpose(-1, -2)


def relaxed_bernoulli_edges(logits: th.Tensor, temperature: float, stochastic: bool) -> th.Tensor:
    """Binary-Concrete (relaxed Bernoulli) edge weights ``sigmoid((logits + logistic noise) / tau)``.

    :param stochastic: draw the logistic noise (False: the noise-free value ``sigmoid(logits / tau)``)
    """
    if stochastic:
        uniform = th.rand_like(logits).clamp(1e-6, 1.0 - 1e-6)
        logits = logits + th.log(uniform) - th.log1p(-uniform)
    return th.sigmoid(logits / temperature)


def group_distance_ratio(features: th.Tensor, groups: th.Tensor, eps: float = 1e-5) -> th.Tensor:
    """GACG's inter/intra group distance ratio, per graph.

    ``R = [sum_k inter_k / (C - 1)^2] / [sum_k intra_k / C + eps]`` over the ``C`` non-empty groups,
    where ``intra_k`` is the mean distance between members of group k (self-distances included)
    and ``inter_k`` the mean distance from members of k to the other alive agents. ``R = 1`` where
    there are fewer than two groups, or where every group is a singleton (the intra-group mean
    would be zero by construction). The ratio is unbounded: it grows without limit as the members
    of a group become identical.

    :param features: ``(..., N, F)`` per-agent features whose grouping is measured
    :param groups: ``(..., N, m)`` memberships, zero rows for dead agents (may carry gradient)
    :param eps: added to the intra-group term
    :return: ``(...)`` ratios
    """
    n = features.shape[-2]
    off_diagonal = ~th.eye(n, dtype=th.bool, device=features.device)
    norms = features.pow(2).sum(-1)
    gram = features @ features.transpose(-1, -2)
    sq = (norms[..., :, None] + norms[..., None, :] - 2 * gram) * off_diagonal
    dist = th.where(sq > 1e-12, sq.clamp_min(1e-12).sqrt(), th.zeros_like(sq))
    alive = groups.sum(-1, keepdim=True)  # (..., N, 1)
    size = groups.sum(-2)  # (..., m)
    # sum_ab w_ak w_bk D_ab and sum_ab w_ak alive_b D_ab, by two matrix products
    within = (groups * (dist @ groups)).sum(-2)
    to_alive = (groups * (dist @ alive)).sum(-2)
    intra = within / (size * size).clamp_min(eps)
    inter = (to_alive - within) / (size * (alive.sum(-2) - size)).clamp_min(eps)
    present = (size > 0.5).to(features.dtype)
    n_groups = present.sum(-1)
    ratio = ((inter * present).sum(-1) / (n_groups - 1).clamp_min(1) ** 2) / (
        (intra * present).sum(-1) / n_groups.clamp_min(1) + eps
    )
    defined = (n_groups > 1.5) & (size > 1.5).any(-1)
    return th.where(defined, ratio, th.ones_like(ratio))
