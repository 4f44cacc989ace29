"""Value-decomposition mixers: combine the agents' chosen-action values into a team value.

Both mixers map ``q_chosen (..., N)`` and ``state (..., S)`` to ``q_tot (..., 1)`` for any leading
dimensions, typically ``(B, T)`` or the ``(M,)`` existing transitions of a batch of episodes: a mixer
is a function of one step, each leading index mixed on its own (the algorithm relies on it). Both are
monotonic in every agent's value (``dQ_tot/dQ_i >= 0``), so the greedy joint action is the
combination of the agents' greedy actions.
"""

from __future__ import annotations

import torch as th
from torch import nn


class VDNMixer(nn.Module):
    """VDN: ``Q_tot = sum_i Q_i``; the state is accepted for a uniform interface and ignored.

    :param n_agents: number of agents N
    :param state_dim: global state length (unused)
    """

    def __init__(self, n_agents: int, state_dim: int | None = None) -> None:
        super().__init__()
        self.n_agents = n_agents

    def forward(self, q_chosen: th.Tensor, state: th.Tensor | None = None) -> th.Tensor:
        """:param q_chosen: ``(..., N)`` :param state: ignored :return: ``(..., 1)``"""
        return q_chosen.sum(-1, keepdim=True)


class QMixer(nn.Module):
    """QMIX (Rashid et al.): a state-conditioned monotonic two-layer mixing network.

    Hypernetworks map the state to the mixing weights, made non-negative with ``abs``:
    ``Q_tot = ELU(q W1(s) + b1(s)) w2(s) + V(s)``, with ``W1: (N, E)``, ``b1: (E,)``, ``w2: (E, 1)``
    and ``V(s)`` a two-layer state-value head. The defaults are pymarl's (E=32, two-layer
    hypernetworks with 64 hidden units).

    :param n_agents: number of agents N
    :param state_dim: global state length S
    :param mixing_embed_dim: width E of the mixing layer
    :param hypernet_layers: 1 (linear hypernetworks) or 2 (one ReLU hidden layer)
    :param hypernet_embed: hidden width of the two-layer hypernetworks
    """

    def __init__(
        self,
        n_agents: int,
        state_dim: int,
        mixing_embed_dim: int = 32,
        hypernet_layers: int = 2,
        hypernet_embed: int = 64,
    ) -> None:
        super().__init__()
        if hypernet_layers not in (1, 2):
            raise ValueError(f"hypernet_layers must be 1 or 2, got {hypernet_layers}")
        self.n_agents = n_agents
        self.state_dim = state_dim
        self.embed_dim = mixing_embed_dim
        self.hyper_w1 = self._hypernet(n_agents * mixing_embed_dim, hypernet_layers, hypernet_embed)
        self.hyper_w2 = self._hypernet(mixing_embed_dim, hypernet_layers, hypernet_embed)
        self.hyper_b1 = nn.Linear(state_dim, mixing_embed_dim)
        self.value = nn.Sequential(
            nn.Linear(state_dim, mixing_embed_dim), nn.ReLU(), nn.Linear(mixing_embed_dim, 1)
        )

    def _hypernet(self, out_dim: int, layers: int, hidden: int) -> nn.Module:
        if layers == 1:
            return nn.Linear(self.state_dim, out_dim)
        return nn.Sequential(nn.Linear(self.state_dim, hidden), nn.ReLU(), nn.Linear(hidden, out_dim))

    def mixing_weights(self, state: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        """Non-negative mixing weights ``W1 (..., N, E)`` and ``w2 (..., E, 1)`` for a state."""
        lead = state.shape[:-1]
        w1 = th.abs(self.hyper_w1(state)).view(*lead, self.n_agents, self.embed_dim)
        w2 = th.abs(self.hyper_w2(state)).view(*lead, self.embed_dim, 1)
        return w1, w2

    def forward(self, q_chosen: th.Tensor, state: th.Tensor) -> th.Tensor:
        """:param q_chosen: ``(..., N)`` value of each agent's chosen action
        :param state: ``(..., S)`` global state, same leading dimensions
        :return: ``(..., 1)`` team value
        """
        if q_chosen.shape[-1] != self.n_agents or state.shape[-1] != self.state_dim:
            raise ValueError(
                f"expected q_chosen (..., {self.n_agents}) and state (..., {self.state_dim}), "
                f"got {tuple(q_chosen.shape)} and {tuple(state.shape)}"
            )
        if q_chosen.shape[:-1] != state.shape[:-1]:
            raise ValueError(
                f"q_chosen and state must share leading dimensions, got {tuple(q_chosen.shape)} and "
                f"{tuple(state.shape)}"
            )
        w1, w2 = self.mixing_weights(state)
        # Broadcast-and-sum rather than batched (1 x N) @ (N x E) matmuls: about twice as fast on CPU.
        hidden = nn.functional.elu((q_chosen.unsqueeze(-1) * w1).sum(-2) + self.hyper_b1(state))
        return (hidden * w2.squeeze(-1)).sum(-1, keepdim=True) + self.value(state)


MIXERS: dict[str, type[nn.Module]] = {"qmix": QMixer, "vdn": VDNMixer}
"""Mixers by config name, each constructed as ``cls(n_agents, state_dim, **kwargs)``."""
