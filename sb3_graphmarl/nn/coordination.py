"""Coordination-graph modules of the value-decomposition family: DICG, GACG and G2ACG.

Each module implements :class:`~sb3_graphmarl.nn.base.CoordinationModule`: ``forward(obs, alive)``
on ``(B, T, N, d)`` observations of all time steps of a batch of episodes at once returns
``(B, T, N, message_dim)`` messages, which the algorithm appends to each agent's recurrent input,
plus an auxiliary loss and graph statistics. Dead agents (``alive`` False) neither send nor
receive, and their messages are zero. Modules are chosen by short name from
:data:`COORDINATION_MODULES` and built as ``cls(obs_dim, n_agents, **kwargs)``.

``obs`` is whatever per-agent feature vector the algorithm passes; the released GACG/DICG code feeds
``[observation, last action, agent id]`` to its feature extractors, which an algorithm reproduces
by passing that concatenation (with ``obs_dim`` set accordingly).
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass

import torch as th
from torch import nn

from sb3_graphmarl.nn.base import CoordinationModule, CoordinationOutput, NoCoordination
from sb3_graphmarl.nn.graph import (
    BilinearAttention,
    DenseGATv2Attention,
    DenseGraphConv,
    attention_entropy,
    gcn_normalize,
)
from sb3_graphmarl.nn.group_graph import (
    GroupDivider,
    cholesky_factor,
    full_window,
    gaussian_edges,
    group_covariance,
    group_distance_ratio,
    masked_minmax,
    one_hot_groups,
    relaxed_bernoulli_edges,
    straight_through_groups,
)


def _mlp(in_dim: int, hidden_dim: int, out_dim: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(in_dim, hidden_dim), nn.ReLU(), nn.Linear(hidden_dim, out_dim))


def _pair_mask(alive: th.Tensor) -> th.Tensor:
    """``(B, T, N, N)`` bool: both ends of the edge are alive."""
    return alive[..., :, None] & alive[..., None, :]


class _CheckedModule(CoordinationModule):
    """Input validation shared by the modules of this file."""

    def _check_inputs(self, obs: th.Tensor, alive: th.Tensor) -> th.Tensor:
        """Raise on wrongly shaped input; return ``alive`` as a bool tensor."""
        if obs.dim() != 4 or obs.shape[2] != self.n_agents or obs.shape[3] != self.obs_dim:
            raise ValueError(
                f"{type(self).__name__} expects obs of shape (B, T, {self.n_agents}, {self.obs_dim}), "
                f"got {tuple(obs.shape)}"
            )
        if alive.shape != obs.shape[:3]:
            raise ValueError(
                f"alive must have shape {tuple(obs.shape[:3])} (B, T, N), got {tuple(alive.shape)}"
            )
        return alive.bool()


class DICGModule(_CheckedModule):
    """Deep Implicit Coordination Graph (DICG) as the QMIX-family baseline runs it.

    ``e0 = encoder(obs)``; attention ``alpha = softmax_j((W_a e0_i) . e0_j)`` over the complete graph
    of alive agents (self-loops included); ``n_layers`` graph convolutions ``H <- tanh(alpha H W + b)``
    without degree normalisation; the residual ``e0 + H``; then an aggregator MLP whose output is the
    message. The released baseline leaves the aggregator out of the optimiser, so it stays a frozen
    random MLP (gradients still pass through it to the encoder, attention and convolutions);
    ``train_aggregator=False`` reproduces that. Unlike the released baseline, which feeds the
    aggregator output to the agent network instead of its input, the output here is a message
    appended to the agent input.

    :param obs_dim: per-agent observation length
    :param n_agents: number of agents N
    :param embed_dim: encoder / convolution / message width (default ``obs_dim``, as the baseline
        keeps the width of its input)
    :param hidden_dim: hidden width of the encoder and the aggregator
    :param n_layers: number of graph convolutions
    :param residual: add the encoder output to the convolution output
    :param train_aggregator: train the aggregator MLP (False: frozen at its initialisation)
    """

    def __init__(
        self,
        obs_dim: int,
        n_agents: int,
        embed_dim: int | None = None,
        hidden_dim: int = 128,
        n_layers: int = 2,
        residual: bool = True,
        train_aggregator: bool = True,
    ) -> None:
        super().__init__(obs_dim, n_agents)
        embed_dim = embed_dim or obs_dim
        self.message_dim = embed_dim
        self.residual = residual
        self.encoder = _mlp(obs_dim, hidden_dim, embed_dim)
        self.attention = BilinearAttention(embed_dim)
        self.convs = nn.ModuleList(
            DenseGraphConv(embed_dim, embed_dim, activation=th.tanh) for _ in range(n_layers)
        )
        self.aggregator = _mlp(embed_dim, hidden_dim, embed_dim)
        self.aggregator.requires_grad_(train_aggregator)

    def forward(self, obs: th.Tensor, alive: th.Tensor) -> CoordinationOutput:
        alive = self._check_inputs(obs, alive)
        # A step's message depends on that step alone, and steps without a live agent (the padding of a
        # batch, most of it on maps whose episodes vary in length) get zeros: compute only the others.
        live_steps = alive.any(dim=-1)  # (B, T)
        live = alive[live_steps]  # (S, N)
        pair_mask = _pair_mask(live)
        embedding = self.encoder(obs[live_steps])
        weights = self.attention(embedding, pair_mask)
        hidden = embedding
        for conv in self.convs:
            hidden = conv(hidden, weights)
        if self.residual:
            hidden = embedding + hidden
        messages = obs.new_zeros(*obs.shape[:3], self.message_dim)
        messages[live_steps] = self.aggregator(hidden) * live[..., None]
        with th.no_grad():
            stats = {"attention_entropy": float(attention_entropy(weights, pair_mask))}
        return CoordinationOutput(messages, obs.new_zeros(()), stats)


GACG_MODES: dict[str, dict[str, bool]] = {
    "official": dict(
        reparameterized=False, per_graph_norm=False, train_group_divider=False, group_loss_grad=False
    ),
    "paper": dict(reparameterized=True, per_graph_norm=True, train_group_divider=True, group_loss_grad=True),
}
"""The switch presets of GACG's graph sampler (see :class:`GroupGraphModule`)."""


@dataclass
class SampledGraph:
    """One group-aware coordination graph per time step of every episode.

    :param edges: ``(B, T, N, N)`` sparse non-negative edge weights (zero for dead agents)
    :param edge_mean: ``(B, T, N, N)`` agent-pair attention ``mu`` (the Gaussian mean)
    :param groups: ``(B, T, N, m)`` one-hot memberships (zero rows for dead agents)
    :param has_window: ``(B, T)`` steps with a full observation window (group-aware Gaussian branch)
    """

    edges: th.Tensor
    edge_mean: th.Tensor
    groups: th.Tensor
    has_window: th.Tensor


@dataclass
class GraphInputs:
    """What the graphs of a batch read that depends on the batch alone, or on the divider where it is
    frozen, packed over the steps with a live agent: a target copy of the module takes it from the
    online copy's pass (``CoordinationOutput.reusable``) instead of computing it again.

    :param live_steps: ``(B, T)`` bool, the steps with a live agent (S of them)
    :param live: ``(S, 1, N)`` bool alive flags of those steps
    :param features: ``(S, 1, N, obs_dim)`` their inputs
    :param has_window: ``(S, 1)`` steps with a full observation window
    :param groups: ``(S, 1, N, m)`` memberships, or None where they are not shared (a divider that trains)
    """

    live_steps: th.Tensor
    live: th.Tensor
    features: th.Tensor
    has_window: th.Tensor
    groups: th.Tensor | None


class GroupGraphModule(_CheckedModule):
    """GACG's group-aware coordination graph; subclasses turn the graph into messages.

    Per step ``t``: ``e = f_ext(o_t)`` (MLP); agent-pair weights ``mu_ij = softmax_j((W_a e_i) . e_j)``;
    where the last ``window`` steps exist, a group divider maps each agent's observations
    ``o_{t-l} .. o_{t-1}`` to one of ``n_groups`` groups, the groups give the covariance ``C`` (see
    :func:`~sb3_graphmarl.nn.group_graph.group_covariance`), every row of edge weights is drawn from
    ``N(mu_i, C)``, symmetrised, min-max normalised and thresholded (weights above
    ``edge_threshold`` are kept, the rest zeroed). Before a full window exists the edges are
    relaxed-Bernoulli draws with logits ``mu``, symmetrised and thresholded. The auxiliary loss is
    ``-group_loss_weight`` times the mean inter/intra group distance ratio of the messages.

    Two presets (``mode``), each switch overridable on its own:

    * ``"official"`` - what the released GACG code does. The edge draw is not reparameterised, so
      the pair predictor ``W_a`` gets no gradient at all; the divider is a frozen random MLP with
      hard argmax groups; min-max normalisations run over all episodes of the batch at each time
      step; the group loss is a number without gradient (the released code computes it on the
      agents' Q-values; here it is computed on the messages, which only changes the logged value).
    * ``"paper"`` - what the GACG paper describes: reparameterised draws
      (``A = mu + Z L^T``, ``L = chol(C)``), per-graph normalisation (no dependence on the other
      episodes of a batch, and the same at acting and training time), a divider trained through
      straight-through Gumbel-softmax groups (Gumbel noise in training mode only; ``eval()`` takes
      the argmax), and a group loss with gradient.

    Departures from the released code in both modes: dead agents are excluded from the attention,
    the groups and the normalisations (the released code treats them as agents with zero
    observations), and each episode's group ratio is computed on its own rather than pooled over
    the batch.

    :param obs_dim: per-agent observation length
    :param n_agents: number of agents N
    :param mode: ``"official"`` or ``"paper"`` preset of the four switches below
    :param n_groups: number of groups m
    :param window: trajectory window l of the divider (``history_len`` is ``window + 1``)
    :param embed_dim: output width of the feature extractor f_ext
    :param edge_threshold: sparsification threshold on the normalised edge weights
    :param covariance_jitter: diagonal term of the group covariance
    :param group_loss_weight: weight of the group-distance term (0 disables it)
    :param extractor_hidden_dim: hidden width of f_ext. The released code uses the agent-input
        width (``obs_dim`` when the module reads the agent input); 64 halves the module's cost
    :param divider_hidden_dim: hidden width of the divider. Its first layer costs
        ``window * obs_dim * divider_hidden_dim`` multiply-adds per agent and step, the largest cost
        of the module, so the default is 16; the released code uses the agent-input width
        (observation + actions + agents, 150 on 3s5z)
    :param divider_input_dim: the divider reads only the first ``divider_input_dim`` features of
        ``obs`` (default: all). The released divider reads the raw observations alone, so a module
        fed ``[observation, last action, agent id]`` reproduces it with the observation length (what
        ``GraphPolicy`` passes by default).
    :param gumbel_temperature: temperature of the straight-through group relaxation
    :param stochastic_graph: draw random graphs (False: the noise-free graph, e.g. for evaluation
        or a deterministic target network)
    :param reparameterized: gradients flow through the edge draws (``"paper"``) or not
    :param per_graph_norm: min-max normalise each graph alone (``"paper"``) or each time step over
        the batch
    :param train_group_divider: train the divider (straight-through groups) or freeze it
    :param group_loss_grad: let the group loss carry gradient
    """

    def __init__(
        self,
        obs_dim: int,
        n_agents: int,
        mode: str = "official",
        n_groups: int = 2,
        window: int = 10,
        embed_dim: int = 10,
        edge_threshold: float = 0.5,
        covariance_jitter: float = 1e-3,
        group_loss_weight: float = 0.01,
        extractor_hidden_dim: int = 64,
        divider_hidden_dim: int = 16,
        divider_input_dim: int | None = None,
        gumbel_temperature: float = 1.0,
        stochastic_graph: bool = True,
        reparameterized: bool | None = None,
        per_graph_norm: bool | None = None,
        train_group_divider: bool | None = None,
        group_loss_grad: bool | None = None,
    ) -> None:
        super().__init__(obs_dim, n_agents)
        if mode not in GACG_MODES:
            raise ValueError(f"unknown GACG mode {mode!r}; choose one of {sorted(GACG_MODES)}")
        divider_input_dim = divider_input_dim or obs_dim
        if not 0 < divider_input_dim <= obs_dim:
            raise ValueError(f"divider_input_dim must be in 1..obs_dim={obs_dim}, got {divider_input_dim}")
        if n_groups < 1 or window < 1:
            raise ValueError(
                f"n_groups and window must be positive, got n_groups={n_groups}, window={window}"
            )
        switches = dict(
            reparameterized=reparameterized,
            per_graph_norm=per_graph_norm,
            train_group_divider=train_group_divider,
            group_loss_grad=group_loss_grad,
        )
        switches = {name: GACG_MODES[mode][name] if on is None else on for name, on in switches.items()}
        self.mode = mode
        self.reparameterized = switches["reparameterized"]
        self.per_graph_norm = switches["per_graph_norm"]
        self.train_group_divider = switches["train_group_divider"]
        self.group_loss_grad = switches["group_loss_grad"]
        self.window = window
        self.history_len = window + 1
        self.embed_dim = embed_dim
        self.edge_threshold = edge_threshold
        self.covariance_jitter = covariance_jitter
        self.group_loss_weight = group_loss_weight
        self.gumbel_temperature = gumbel_temperature
        self.stochastic_graph = stochastic_graph
        self.feature_extractor = _mlp(obs_dim, extractor_hidden_dim, embed_dim)
        self.pair_predictor = BilinearAttention(embed_dim)
        self.divider_input_dim = divider_input_dim
        self.group_divider = GroupDivider(divider_input_dim, window, n_groups, divider_hidden_dim)
        self.group_divider.requires_grad_(self.train_group_divider)

    # ------------------------------------------------------------------ graph
    def edge_mean(self, embedding: th.Tensor, pair_mask: th.Tensor) -> th.Tensor:
        """Agent-pair weights ``mu`` ``(B, T, N, N)``, rows summing to one over alive agents."""
        return self.pair_predictor(embedding, pair_mask)

    def divide_groups(
        self, obs: th.Tensor, alive: th.Tensor, last_step: bool = False, steps: th.Tensor | None = None
    ) -> th.Tensor:
        """One-hot group memberships ``(B, T, N, m)`` from the observation windows.

        :param last_step: only the final step's, ``(B, 1, N, m)``
        :param steps: ``(B, T)`` bool: only the marked steps', packed as ``(S, N, m)``; exact at the steps
            with a full window of marked steps, the only ones whose groups are used
            (:meth:`GroupDivider.on_steps`)
        """
        obs = obs[..., : self.divider_input_dim]
        if last_step:
            divider, alive = self.group_divider.last_step, alive[:, -1:]
        elif steps is not None:
            divider, alive = functools.partial(self.group_divider.on_steps, steps=steps), alive[steps]
        else:
            divider = self.group_divider
        if not self.train_group_divider:
            with th.no_grad():
                return one_hot_groups(divider(obs)) * alive[..., None]
        logits = divider(obs)
        stochastic = self.stochastic_graph and self.training
        return straight_through_groups(logits, self.gumbel_temperature, stochastic) * alive[..., None]

    def _noise(self, like: th.Tensor) -> th.Tensor:
        return th.randn_like(like) if self.stochastic_graph else th.zeros_like(like)

    def sample_graph(
        self, obs: th.Tensor, embedding: th.Tensor, alive: th.Tensor, last_step: bool = False
    ) -> SampledGraph:
        """Draw the sparse group-aware graph of every step.

        :param last_step: of the final step only: ``obs`` and ``alive`` hold the divider's history, and
            ``embedding`` that step's f_ext features ``(B, 1, N, embed_dim)``
        """
        groups = self.divide_groups(obs, alive, last_step=last_step)
        has_window = full_window(alive, self.window)
        if last_step:
            has_window, alive = has_window[:, -1:], alive[:, -1:]
        return self.graph_from_groups(embedding, alive, groups, has_window)

    def graph_from_groups(
        self,
        embedding: th.Tensor,
        alive: th.Tensor,
        groups: th.Tensor,
        has_window: th.Tensor,
        steps: th.Tensor | None = None,
    ) -> SampledGraph:
        """Draw the sparse group-aware graph of every step from its group memberships.

        :param embedding: ``(B, T, N, embed_dim)`` f_ext features
        :param alive: ``(B, T, N)`` bool
        :param groups: ``(B, T, N, m)`` memberships (see :meth:`divide_groups`)
        :param has_window: ``(B, T)`` steps with a full observation window
        :param steps: ``(B, T)`` bool: the inputs hold only these steps, packed as ``(S, 1, ...)`` (the
            batch-scope normalisation still groups them by time step)
        """
        pair_mask = _pair_mask(alive)
        with th.set_grad_enabled(th.is_grad_enabled() and self.reparameterized):
            mean = self.edge_mean(embedding, pair_mask)
        groups = groups * has_window[..., None, None]
        with th.set_grad_enabled(th.is_grad_enabled() and self.reparameterized):
            scope = "graph" if self.per_graph_norm else "batch"
            window_mask = pair_mask & has_window[..., None, None]
            cov = group_covariance(groups, window_mask, self.covariance_jitter, scope, steps)
            grouped = gaussian_edges(mean, cholesky_factor(cov), self._noise(mean))
            grouped = 0.5 * (grouped + grouped.transpose(-1, -2))
            grouped = masked_minmax(grouped, window_mask, scope, 1.0, steps)
            warmup = relaxed_bernoulli_edges(mean, 1.0, self.stochastic_graph)
            warmup = 0.5 * (warmup + warmup.transpose(-1, -2))
            edges = th.where(has_window[..., None, None], grouped, warmup)
            edges = edges * (edges > self.edge_threshold) * pair_mask
        return SampledGraph(edges, mean, groups, has_window)

    # --------------------------------------------------------------- messages
    def propagate(
        self, embedding: th.Tensor, graph: SampledGraph, alive: th.Tensor
    ) -> tuple[th.Tensor, dict[str, th.Tensor]]:
        """Messages ``(B, T, N, message_dim)`` from the node embeddings over the sampled graph, and
        diagnostics of the propagation (scalar tensors)."""
        raise NotImplementedError

    def group_loss(self, messages: th.Tensor, graph: SampledGraph, alive: th.Tensor) -> th.Tensor:
        """``-group_loss_weight`` x the mean group distance ratio over the steps with groups."""
        valid = graph.has_window & alive.any(-1)
        if self.group_loss_weight == 0 or not bool(valid.any()):
            return messages.new_zeros(())
        with th.set_grad_enabled(th.is_grad_enabled() and self.group_loss_grad):
            ratio = group_distance_ratio(messages[valid], graph.groups[valid])
            return -self.group_loss_weight * ratio.mean()

    def graph_stats(self, graph: SampledGraph, alive: th.Tensor) -> dict[str, th.Tensor]:
        """Scalar diagnostics (tensors; converted to floats in :meth:`forward`)."""
        pair_mask = _pair_mask(alive)
        grouped = graph.has_window & alive.any(-1)
        sizes = graph.groups[grouped].sum(-2)  # (G, m)
        n_grouped = max(sizes.shape[0], 1)
        return {
            "edge_density": (graph.edges > 0).sum() / pair_mask.sum().clamp_min(1),
            "attention_entropy": attention_entropy(graph.edge_mean, pair_mask),
            "group_size_max": sizes.amax(-1).sum() / n_grouped,
            "groups_used": (sizes > 0).sum() / n_grouped,
        }

    def graph_inputs(self, obs: th.Tensor, alive: th.Tensor, reuse: GraphInputs | None = None) -> GraphInputs:
        """The graphs' inputs that depend on the batch alone (and on the frozen divider): see
        :class:`GraphInputs`. ``reuse``: those of a copy of this module on the same batch; its groups are
        taken only where it holds them, which it does only if its divider is frozen."""
        if reuse is not None:
            if reuse.live_steps.shape != alive.shape[:2] or reuse.features.shape[-1] != obs.shape[-1]:
                raise ValueError(
                    f"reuse holds graph inputs of a batch of shape {tuple(reuse.live_steps.shape)} with "
                    f"{reuse.features.shape[-1]} features, not of this batch {tuple(obs.shape)}"
                )
            if reuse.groups is not None:
                return reuse
            return dataclasses.replace(reuse, groups=self._live_groups(obs, alive, reuse.live_steps))
        # A step's graph and message depend on that step alone (only the divider reads a window), so, as in
        # DICG, they are computed for the steps with a live agent only, packed as (S, 1, ...): a padded
        # batch is mostly steps past the end of its shorter episodes.
        live_steps = alive.any(dim=-1)  # (B, T)
        return GraphInputs(
            live_steps=live_steps,
            live=alive[live_steps][:, None],
            features=obs[live_steps][:, None],
            has_window=full_window(alive, self.window)[live_steps][:, None],
            groups=self._live_groups(obs, alive, live_steps),
        )

    def _live_groups(self, obs: th.Tensor, alive: th.Tensor, live_steps: th.Tensor) -> th.Tensor:
        return self.divide_groups(obs, alive, steps=live_steps)[:, None]

    def _live_messages(
        self, inputs: GraphInputs
    ) -> tuple[th.Tensor, SampledGraph, dict[str, th.Tensor]]:
        """Messages ``(S, 1, N, message_dim)`` of the live steps, their graph and propagation diagnostics."""
        embedding = self.feature_extractor(inputs.features)
        graph = self.graph_from_groups(
            embedding, inputs.live, inputs.groups, inputs.has_window, steps=inputs.live_steps
        )
        live_messages, propagation_stats = self.propagate(embedding, graph, inputs.live)
        return live_messages * inputs.live[..., None], graph, propagation_stats

    def _unpack(self, obs: th.Tensor, live_steps: th.Tensor, live_messages: th.Tensor) -> th.Tensor:
        messages = obs.new_zeros(*obs.shape[:3], self.message_dim)
        messages[live_steps] = live_messages[:, 0]
        return messages

    def forward(self, obs: th.Tensor, alive: th.Tensor) -> CoordinationOutput:
        alive = self._check_inputs(obs, alive)
        inputs = self.graph_inputs(obs, alive)
        live_messages, graph, propagation_stats = self._live_messages(inputs)
        aux_loss = self.group_loss(live_messages, graph, inputs.live)
        with th.no_grad():
            stats = {**self.graph_stats(graph, inputs.live), **propagation_stats}
            stats["group_loss"] = aux_loss.detach()
            names = list(stats)
            values = th.stack([stats[name].to(th.float32).reshape(()) for name in names])
        # A divider that trains differs between the online and the target copy: its groups are not handed on.
        reusable = dataclasses.replace(inputs, groups=None) if self.train_group_divider else inputs
        return CoordinationOutput(
            self._unpack(obs, inputs.live_steps, live_messages),
            aux_loss,
            dict(zip(names, values.tolist())),
            reusable,
        )

    def messages(self, obs: th.Tensor, alive: th.Tensor, reuse: GraphInputs | None = None) -> th.Tensor:
        alive = self._check_inputs(obs, alive)
        inputs = self.graph_inputs(obs, alive, reuse)
        live_messages, _, _ = self._live_messages(inputs)
        return self._unpack(obs, inputs.live_steps, live_messages)

    def step_messages(self, obs: th.Tensor, alive: th.Tensor) -> th.Tensor:
        """The final step's messages, computed for that step alone rather than for all ``window + 1``
        steps of an acting history as :meth:`forward` would (the graph needs the history only for the
        group divider's window). Same distribution as ``forward(...).messages[:, -1:]``; the random edge
        draws differ, as they cover one step, not all.
        """
        alive = self._check_inputs(obs, alive)
        embedding = self.feature_extractor(obs[:, -1:])
        graph = self.sample_graph(obs, embedding, alive, last_step=True)
        messages, _ = self.propagate(embedding, graph, alive[:, -1:])
        return messages * alive[:, -1:, :, None]


def _message_dim(obs_dim: int, message_coef: float, multiple: int = 1) -> int:
    """``int(message_coef * obs_dim)`` rounded down to a multiple of ``multiple``, and at least ``multiple``
    (one dimension per head: the paper's 8 heads at coefficient 0.5 still fit a small observation)."""
    if not message_coef > 0:
        raise ValueError(f"message_coef must be positive, got {message_coef}")
    return max(multiple, int(message_coef * obs_dim) // multiple * multiple)


class GACGModule(GroupGraphModule):
    """Group-Aware Coordination Graph (GACG, Duan et al. 2024).

    The graph of :class:`GroupGraphModule`, then ``n_layers`` graph convolutions
    ``H <- tanh(A H W + b)`` on the raw sampled weights (no degree normalisation, no forced
    self-loops), starting from the f_ext embedding. The last layer's output is the message, of
    length ``int(message_coef * obs_dim)`` (the released configuration uses 0.3).

    :param obs_dim: per-agent observation length
    :param n_agents: number of agents N
    :param message_coef: message length as a fraction of ``obs_dim``
    :param n_layers: number of graph convolutions
    :param kwargs: graph options of :class:`GroupGraphModule` (``mode``, ``n_groups``, ``window``...)
    """

    def __init__(
        self, obs_dim: int, n_agents: int, message_coef: float = 0.3, n_layers: int = 2, **kwargs
    ) -> None:
        super().__init__(obs_dim, n_agents, **kwargs)
        if n_layers < 1:
            raise ValueError(f"n_layers must be positive, got {n_layers}")
        self.message_dim = _message_dim(obs_dim, message_coef)
        widths = [self.embed_dim] + [self.message_dim] * n_layers
        self.convs = nn.ModuleList(
            DenseGraphConv(widths[k], widths[k + 1], activation=th.tanh) for k in range(n_layers)
        )

    def propagate(
        self, embedding: th.Tensor, graph: SampledGraph, alive: th.Tensor
    ) -> tuple[th.Tensor, dict[str, th.Tensor]]:
        hidden = embedding
        for conv in self.convs:
            hidden = conv(hidden, graph.edges)
        return hidden, {}


class G2ACGModule(GroupGraphModule):
    """Group Attention Aware Coordination Graph (G2ACG, Fang et al. 2025).

    On GACG's sampled graph ``C_t`` (:class:`GroupGraphModule`), GATv2 scores
    ``z_ij = a^T LeakyReLU(W [e_i || e_j])`` (slope 0.2), ``mu_ij = softmax_j z_ij`` over the sampled
    neighbourhood ``{j : C_ij > 0}`` (plus the node itself with ``add_self_loops``), one set per
    head; then ``n_layers`` propagations ``E(l) = ReLU(D^-1/2 M D^-1/2 E(l-1) W_c(l))`` with
    ``D_ii = sum_j M_ij``, per head, head outputs concatenated. ``E(0)`` is the f_ext embedding and
    the last ``E`` is the message, of length ``int(message_coef * obs_dim)`` rounded down to a
    multiple of ``heads``. The defaults are the best setting of the paper's ablations (heads 1 vs 8 at
    coefficient 0.5, layers 1 to 4): 8 heads, coefficient 0.5, 2 layers. A single head at GACG's
    released message length is ``heads=1, message_coef=0.3``.

    Reading of the paper: ``M = mu`` (``weight_by_edges=False``, the default). The paper gives
    ``D_ii = sum_j mu_ij``, which for a softmax over the neighbourhood is 1, so the normalisation is
    then the identity and ``C_t`` acts as the neighbourhood mask of the attention. With
    ``weight_by_edges=True`` the sampled weights also scale the attention, ``M = mu * (C_t + I)``
    (``I`` only with ``add_self_loops``), and ``D`` is the row sum of that ``M``, a true GCN
    normalisation. Under the default reading the sampled weights reach the messages only through
    the neighbourhood mask, so the pair predictor ``W_a`` gets no gradient in either mode.

    :param obs_dim: per-agent observation length
    :param n_agents: number of agents N
    :param heads: number of attention heads h
    :param n_layers: number of propagation layers n
    :param message_coef: message length as a fraction of ``obs_dim``
    :param attention_dim: per-head width of the GATv2 ``W``. The default splits ``embed_dim`` (the
        width of the scored features) over the heads, with at least 2 per head: with a single unit
        ``a LeakyReLU(q_i + k_j)`` is monotone in ``k_j`` and the ranking would be static again.
        The cost of the scores grows with ``heads * attention_dim``.
    :param negative_slope: LeakyReLU slope of the scores
    :param add_self_loops: every alive agent is in its own neighbourhood (keeps nodes without a
        sampled edge from losing their own features)
    :param weight_by_edges: ``M = mu * (C_t + I)`` instead of ``M = mu`` (see above)
    :param kwargs: graph options of :class:`GroupGraphModule` (``mode``, ``n_groups``, ``window``...)
    """

    def __init__(
        self,
        obs_dim: int,
        n_agents: int,
        heads: int = 8,
        n_layers: int = 2,
        message_coef: float = 0.5,
        attention_dim: int | None = None,
        negative_slope: float = 0.2,
        add_self_loops: bool = True,
        weight_by_edges: bool = False,
        **kwargs,
    ) -> None:
        super().__init__(obs_dim, n_agents, **kwargs)
        if heads < 1 or n_layers < 1:
            raise ValueError(f"heads and n_layers must be positive, got heads={heads}, n_layers={n_layers}")
        self.heads = heads
        self.add_self_loops = add_self_loops
        self.weight_by_edges = weight_by_edges
        self.message_dim = _message_dim(obs_dim, message_coef, heads)
        head_dim = self.message_dim // heads
        attention_dim = attention_dim or max(2, -(-self.embed_dim // heads))
        self.attention = DenseGATv2Attention(self.embed_dim, attention_dim, heads, negative_slope)
        widths = [self.embed_dim] + [self.message_dim] * n_layers
        self.convs = nn.ModuleList(
            DenseGraphConv(widths[k], head_dim, heads=heads, activation=th.relu) for k in range(n_layers)
        )

    def neighbourhood(self, graph: SampledGraph, alive: th.Tensor) -> th.Tensor:
        """``(B, T, N, N)`` bool: the sampled edges, plus self-loops of alive agents if enabled."""
        allowed = graph.edges > 0
        if self.add_self_loops:
            self_loops = th.eye(alive.shape[-1], dtype=th.bool, device=alive.device) & alive[..., None]
            allowed = allowed | self_loops
        return allowed

    def propagation_matrix(self, attention: th.Tensor, graph: SampledGraph, alive: th.Tensor) -> th.Tensor:
        """``D^-1/2 M D^-1/2`` per head, ``(B, T, h, N, N)``."""
        if not self.weight_by_edges:
            # M = mu: every row sums to one (or is empty), and the neighbourhoods are symmetric, so every
            # column with an entry is a row summing to one: D = I wherever M is non-zero.
            return attention
        weights = graph.edges
        if self.add_self_loops:
            weights = weights + th.diag_embed(alive.to(weights.dtype))
        return gcn_normalize(attention * weights[..., None, :, :])

    def propagate(
        self, embedding: th.Tensor, graph: SampledGraph, alive: th.Tensor
    ) -> tuple[th.Tensor, dict[str, th.Tensor]]:
        allowed = self.neighbourhood(graph, alive)
        attention = self.attention(embedding, allowed)
        adjacency = self.propagation_matrix(attention, graph, alive)
        hidden = embedding
        for conv in self.convs:
            hidden = conv(hidden, adjacency)
        with th.no_grad():
            entropy = attention_entropy(attention, allowed[..., None, :, :])
        return hidden, {"gat_attention_entropy": entropy}


COORDINATION_MODULES: dict[str, type[CoordinationModule]] = {
    "none": NoCoordination,
    "dicg": DICGModule,
    "gacg": GACGModule,
    "g2acg": G2ACGModule,
}
"""Coordination modules by config name, each constructed as ``cls(obs_dim, n_agents, **kwargs)``."""


def make_coordination_module(name: str, obs_dim: int, n_agents: int, **kwargs) -> CoordinationModule:
    """Build a coordination module from its short name (a key of :data:`COORDINATION_MODULES`)."""
    if name not in COORDINATION_MODULES:
        raise ValueError(
            f"unknown coordination module {name!r}; choose one of {sorted(COORDINATION_MODULES)}"
        )
    return COORDINATION_MODULES[name](obs_dim, n_agents, **kwargs)
