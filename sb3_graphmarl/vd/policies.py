"""``GraphPolicy``: recurrent agents with graph messages and a value-decomposition mixer.

Per step, agent ``i`` gets ``[o_i, onehot(a_i at t-1), onehot(i), m_i]`` where ``m_i`` is the message
of the coordination module (none for QMIX). One network, shared by all agents, maps it through
``Linear -> ReLU -> GRU -> Linear`` to Q-values; the mixer turns the chosen agents' Q-values and the
global state into ``Q_tot``. The policy holds the online and target copies of both parts, so that
everything is saved in ``policy.pth``.
"""

from __future__ import annotations

import contextlib
import inspect
from collections.abc import Sequence
from typing import Any, ClassVar, NamedTuple

import numpy as np
import torch as th
import torch.nn.functional as F
from gymnasium import spaces
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import PyTorchObs, Schedule
from torch import nn

from sb3_graphmarl.adapters.layout import check_joint_spaces
from sb3_graphmarl.common.finite import check_finite_observation
from sb3_graphmarl.common.joint_layout import with_agent_ids
from sb3_graphmarl.nn.base import CoordinationModule, CoordinationOutput


class GraphPolicyState(NamedTuple):
    """Recurrent state carried between acting steps, one row per env.

    While the algorithm collects, its parts are tensors on the policy's device (no copy between host and
    device but the observation in and the actions out); ``predict`` takes and returns them as numpy
    arrays, SB3's contract for the ``state`` of a recurrent policy.

    :param hidden: ``(n_envs, N, hidden_dim)`` GRU state
    :param last_action: ``(n_envs, N)`` previous joint action, -1 at the start of an episode
    :param feature_history: ``(n_envs, history_len, N, coordination_dim)`` the coordination module's
        inputs of the most recent steps (oldest first), zeros before the episode start
    :param alive_history: ``(n_envs, history_len, N)`` alive flags matching ``feature_history``
        (False before the episode start)
    """

    hidden: th.Tensor
    last_action: th.Tensor
    feature_history: th.Tensor
    alive_history: th.Tensor

    def numpy(self) -> GraphPolicyState:
        """The state as numpy arrays (as ``predict`` returns it)."""
        return GraphPolicyState(*(part.cpu().numpy() for part in self))


#: What each part of :class:`GraphPolicyState` holds at the start of an episode (its dtype follows: float32
#: GRU state and history, long previous action, bool alive flags).
EPISODE_START = GraphPolicyState(hidden=0.0, last_action=-1, feature_history=0.0, alive_history=False)


def one_hot_or_zero(indices: th.Tensor, n_classes: int) -> th.Tensor:
    """One-hot encode ``indices``; index -1 encodes as all zeros (no previous action).

    A comparison rather than ``F.one_hot``, which validates its input with a costly min/max per call.
    """
    return (indices.unsqueeze(-1) == th.arange(n_classes, device=indices.device)).float()


def masked_argmax(q_values: th.Tensor, action_mask: th.Tensor) -> th.Tensor:
    """Greedy action among the available ones (``action_mask`` True where available)."""
    return q_values.masked_fill(~action_mask, -th.inf).argmax(dim=-1)


def resolve_coordination(coordination: str | type[CoordinationModule]) -> type[CoordinationModule]:
    """Map a name of ``sb3_graphmarl.nn.coordination.COORDINATION_MODULES`` (or a class) to its class."""
    if not isinstance(coordination, str):
        return coordination
    from sb3_graphmarl.nn.coordination import COORDINATION_MODULES

    if coordination not in COORDINATION_MODULES:
        raise ValueError(
            f"Unknown coordination module {coordination!r}; choose one of {sorted(COORDINATION_MODULES)}."
        )
    return COORDINATION_MODULES[coordination]


def build_mixer(
    mixer: str | type[nn.Module], n_agents: int, state_dim: int, mixer_kwargs: dict[str, Any]
) -> nn.Module:
    """Build the mixer ``mixer(q_chosen (B, T, N), state (B, T, S)) -> (B, T, 1)``.

    :param mixer: a name of ``sb3_graphmarl.nn.mixers.MIXERS`` (``"qmix"``, ``"vdn"``) or a module class,
        built as ``cls(n_agents, state_dim, **mixer_kwargs)``
    """
    if isinstance(mixer, str):
        from sb3_graphmarl.nn.mixers import MIXERS

        if mixer not in MIXERS:
            raise ValueError(
                f"Unknown mixer {mixer!r}; choose one of {sorted(MIXERS)} (or pass a module class)."
            )
        mixer = MIXERS[mixer]
    return mixer(n_agents, state_dim, **mixer_kwargs)


def length_spans(lengths: Sequence[int], horizon: int, n_spans: int = 8) -> list[tuple[int, int, int]]:
    """Spans of steps ``(start, stop, n_live)`` that cover every valid step of episodes of ``lengths``
    (sorted longest first), each over its ``n_live`` longest episodes: those still going at ``start``.
    The spans end at the lengths of every ``len(lengths) / n_spans``-th episode, so at most about a
    ``1 / n_spans`` share of the episodes runs past its end in a span.

    :param lengths: valid steps of each episode, in non-increasing order
    :param horizon: the padded length (at least the longest episode)
    :param n_spans: the most spans
    """
    if any(a < b for a, b in zip(lengths, lengths[1:])):
        raise ValueError(f"lengths must be sorted longest first, got {list(lengths)}")
    if not lengths or lengths[0] > horizon or lengths[-1] < 0:
        raise ValueError(f"lengths {list(lengths)} must be non-empty and in [0, horizon {horizon}]")
    n_episodes = len(lengths)
    ascending = lengths[::-1]
    stops = sorted({ascending[min(n_episodes - 1, -(-k * n_episodes // n_spans) - 1)] for k in range(1, n_spans + 1)})
    spans, start = [], 0
    for stop in stops:
        if stop > start:
            spans.append((start, stop, sum(1 for length in lengths if length > start)))
            start = stop
    return spans


class GraphQNetwork(nn.Module):
    """Coordination module plus the shared recurrent agent network.

    :param obs_dim: per-agent observation length
    :param n_agents: number of agents N
    :param n_actions: actions per agent A
    :param coordination_class: the coordination module's class, built as
        ``cls(coordination_dim, n_agents, **coordination_kwargs)``
    :param coordination_kwargs: its keyword arguments
    :param coordination_input: what the module reads: ``"agent_input"`` (``[obs, last action, agent id]``,
        as the released DICG/GACG code does) or ``"obs"`` (the observations alone)
    :param hidden_dim: width of the input layer and of the GRU
    :param obs_last_action: append the one-hot previous action to the agent input
    :param obs_agent_id: append the one-hot agent index to the agent input
    """

    def __init__(
        self,
        obs_dim: int,
        n_agents: int,
        n_actions: int,
        coordination_class: type[CoordinationModule],
        coordination_kwargs: dict[str, Any],
        coordination_input: str = "agent_input",
        hidden_dim: int = 64,
        obs_last_action: bool = True,
        obs_agent_id: bool = True,
    ) -> None:
        super().__init__()
        if coordination_input not in ("agent_input", "obs"):
            raise ValueError(f"coordination_input must be 'agent_input' or 'obs', got {coordination_input!r}")
        self.obs_dim, self.n_agents, self.n_actions = obs_dim, n_agents, n_actions
        self.hidden_dim = hidden_dim
        self.obs_last_action, self.obs_agent_id = obs_last_action, obs_agent_id
        self.coordination_input = coordination_input
        self.base_input_dim = (
            obs_dim + (n_actions if obs_last_action else 0) + (n_agents if obs_agent_id else 0)
        )
        self.coordination_reads_agent_input = (
            coordination_input == "agent_input" and coordination_class.reads_inputs
        )
        self.coordination_dim = self.base_input_dim if self.coordination_reads_agent_input else obs_dim
        from sb3_graphmarl.nn.coordination import GroupGraphModule

        if self.coordination_reads_agent_input and issubclass(coordination_class, GroupGraphModule):
            # GACG's released divider reads its window's raw observations, not the last actions and ids
            coordination_kwargs = {"divider_input_dim": obs_dim, **coordination_kwargs}
        try:
            self.coordination = coordination_class(self.coordination_dim, n_agents, **coordination_kwargs)
        except TypeError as error:
            raise TypeError(
                f"coordination_kwargs {coordination_kwargs} do not fit {coordination_class.__name__}"
                f"{inspect.signature(coordination_class)}: {error}"
            ) from error
        self.input_layer = nn.Linear(self.base_input_dim + self.coordination.message_dim, hidden_dim)
        self.rnn = nn.GRU(hidden_dim, hidden_dim, batch_first=True)
        self.q_head = nn.Linear(hidden_dim, n_actions)

    def base_inputs(self, obs: th.Tensor, last_actions: th.Tensor) -> th.Tensor:
        """``(B, T, N, base_input_dim)`` inputs ``[obs, last action one-hot, agent id one-hot]``."""
        parts = [obs]
        if self.obs_last_action:
            parts.append(one_hot_or_zero(last_actions, self.n_actions))
        return with_agent_ids(parts, self.n_agents if self.obs_agent_id else 0)

    def coordination_features(self, obs: th.Tensor, last_actions: th.Tensor) -> th.Tensor:
        """What the coordination module reads (see ``coordination_input``; the bare observations for a
        module that does not read its input)."""
        return self.base_inputs(obs, last_actions) if self.coordination_reads_agent_input else obs

    def _recurrent_q(
        self,
        obs: th.Tensor,
        last_actions: th.Tensor,
        messages: th.Tensor,
        lengths: th.Tensor | None,
        base_inputs: th.Tensor | None = None,
    ) -> th.Tensor:
        """Run the agent network over ``(B, T, N, ·)`` episodes from a zero state; return ``(B, T, N, A)`` Q.

        With ``lengths`` (``(B,)`` valid steps per episode) the network skips most of the padding, which
        in a batch of episodes of mixed lengths is most of the work: the episodes, longest first (as the
        replay samples them; else they are gathered in that order), are run in a few spans of steps
        (:func:`length_spans`), each over the episodes still going at its first step, the GRU state
        carried from span to span. The agent inputs are read span by span, for those episodes only.
        The valid steps get the Q-values of the padded run (up to float order); padded steps get
        ``q_head(0)``. Unlike packing (one sequence batch per step), each span is one dense GRU call,
        whose backward pass is fast on the CPU too.

        :param base_inputs: ``base_inputs(obs, last_actions)`` where already built (None: the input layer
            reads the observations and last actions part by part, see :meth:`_input_features`)
        """
        parts = [obs, last_actions, messages, base_inputs]
        if lengths is None:
            return self._agent_network(self._input_features(*parts), None)[0]
        batch, horizon, n_agents, _ = obs.shape
        order = th.argsort(lengths, descending=True, stable=True)
        in_order = bool((order == th.arange(batch, device=order.device)).all())  # as the replay samples
        spans = length_spans(lengths[order].tolist(), horizon)
        if not in_order:
            parts = [None if part is None else part.index_select(0, order) for part in parts]
        # Spans as slices of one split, so that where the inputs carry gradients (messages) the backward
        # pass writes each input once, not a full-size gradient per span.
        widths = [stop - start for start, stop, _ in spans]
        pieces = [
            [None] * len(spans) if part is None else part[:, : spans[-1][1]].split(widths, dim=1)
            for part in parts
        ]
        q_values = self.q_head(obs.new_zeros(self.hidden_dim)).expand(batch, horizon, n_agents, -1).clone()
        hidden = None
        for *span_parts, (start, stop, n_live) in zip(*pieces, spans):
            if hidden is not None:
                hidden = hidden[:, : n_live * n_agents]
            features = self._input_features(*(None if part is None else part[:n_live] for part in span_parts))
            span_q, hidden = self._agent_network(features, hidden)
            q_values[:n_live, start:stop] = span_q
        return q_values if in_order else q_values[th.argsort(order)]

    def _input_features(
        self,
        obs: th.Tensor,
        last_actions: th.Tensor,
        messages: th.Tensor,
        base_inputs: th.Tensor | None,
    ) -> th.Tensor:
        """``ReLU(input_layer([obs, last action, agent id, message]))`` of some episodes' steps.

        The layer is applied part by part rather than to the concatenation, which is never built here (a
        batch of episodes' inputs is large, and the one-hot parts are mostly zeros): a product on the
        observations, the last action's weight column (none before the first action), the agent id's
        column as a per-agent bias, and a product on the messages, whose gradient the backward pass then
        forms alone. ``base_inputs``: ``base_inputs(obs, last_actions)`` where built anyway (the input of a
        coordination module that reads it), then read in one product.
        """
        weight, bias = self.input_layer.weight, self.input_layer.bias
        if base_inputs is not None:
            features = F.linear(base_inputs, weight[:, : self.base_input_dim], bias)
        else:
            features = F.linear(obs, weight[:, : self.obs_dim], bias)
            column = self.obs_dim
            if self.obs_last_action:
                actions = weight[:, column : column + self.n_actions].t()
                # row 0 for "no previous action" (-1): zero, as its one-hot encoding
                table = th.cat([actions.new_zeros(1, self.hidden_dim), actions])
                features = features + F.embedding(last_actions + 1, table)
                column += self.n_actions
            if self.obs_agent_id:
                features = features + weight[:, column : column + self.n_agents].t()
        if messages.shape[-1]:
            features = features + F.linear(messages, weight[:, self.base_input_dim :])
        return F.relu(features)

    def _agent_network(self, features: th.Tensor, hidden: th.Tensor | None) -> tuple[th.Tensor, th.Tensor]:
        """``GRU -> Linear`` over ``(B, T, N, hidden_dim)`` input features from GRU state ``hidden``
        (``(1, B * N, hidden_dim)``; None: zero); return ``(B, T, N, A)`` Q-values and the last state."""
        batch, horizon, n_agents, _ = features.shape
        # One GRU sequence per (episode, agent): parameters are shared across agents.
        features = features.transpose(1, 2).reshape(batch * n_agents, horizon, self.hidden_dim)
        outputs, hidden = self.rnn(features, hidden)
        q_values = self.q_head(outputs).reshape(batch, n_agents, horizon, self.n_actions).transpose(1, 2)
        return q_values, hidden

    def forward(
        self,
        obs: th.Tensor,
        last_actions: th.Tensor,
        alive: th.Tensor,
        lengths: th.Tensor | None = None,
        reuse: CoordinationOutput | None = None,
        features: th.Tensor | None = None,
    ) -> tuple[th.Tensor, CoordinationOutput]:
        """Q-values of whole episodes, from a zero GRU state.

        :param obs: ``(B, T, N, obs_dim)``
        :param last_actions: ``(B, T, N)`` long, the action before each step (-1 at t = 0)
        :param alive: ``(B, T, N)`` bool
        :param lengths: ``(B,)`` valid steps of each episode, to skip the padding (see :meth:`_recurrent_q`)
        :param reuse: the coordination output of a copy of this network on the same batch (the online
            network's, for the target network's pass): the messages are then computed alone
            (:meth:`~sb3_graphmarl.nn.base.CoordinationModule.messages`, taking what that pass computed from
            the batch alone), and the output holds no auxiliary loss and no diagnostics
        :param features: ``coordination_features(obs, last_actions)`` where already built (they depend on
            the batch alone, so one build serves the online and the target network)
        :return: ``(B, T, N, A)`` Q-values and the coordination output
        """
        if features is None:
            features = self.coordination_features(obs, last_actions)
        if reuse is None:
            coordination = self.coordination(features, alive)
        else:
            messages = self.coordination.messages(features, alive, reuse.reusable)
            coordination = CoordinationOutput(messages, obs.new_zeros(()))
        base = features if self.coordination_reads_agent_input else None
        q_values = self._recurrent_q(obs, last_actions, coordination.messages, lengths, base_inputs=base)
        return q_values, coordination

    def step(
        self,
        obs: th.Tensor,
        last_actions: th.Tensor,
        feature_history: th.Tensor,
        alive_history: th.Tensor,
        hidden: th.Tensor,
    ) -> tuple[th.Tensor, th.Tensor]:
        """Q-values of one step from the carried state.

        :param obs: ``(B, 1, N, obs_dim)`` this step's observations
        :param last_actions: ``(B, 1, N)`` the actions before it (-1 at an episode start)
        :param feature_history: ``(B, L, N, coordination_dim)`` the module's inputs of the last
            ``L = history_len`` steps, this step last (zeros before the episode start)
        :param alive_history: ``(B, L, N)`` (False before the episode start)
        :param hidden: ``(B, N, hidden_dim)``
        :return: ``(B, N, A)`` Q-values and the next GRU state
        """
        messages = self.coordination.step_messages(feature_history, alive_history)
        batch, _, n_agents, _ = obs.shape
        base = feature_history[:, -1:] if self.coordination_reads_agent_input else None
        features = self._input_features(obs, last_actions, messages, base)
        features = features.reshape(batch * n_agents, self.hidden_dim)
        # A single GRU cell step with the sequence GRU's weights: the same function, less overhead.
        rnn = self.rnn
        hidden = th.gru_cell(
            features,
            hidden.reshape(batch * n_agents, self.hidden_dim),
            rnn.weight_ih_l0,
            rnn.weight_hh_l0,
            rnn.bias_ih_l0,
            rnn.bias_hh_l0,
        )
        hidden = hidden.reshape(batch, n_agents, self.hidden_dim)
        return self.q_head(hidden), hidden


class GraphPolicy(BasePolicy):
    """Agent network + graph-message module + mixer, with target copies, for the joint layout.

    :param observation_space: the joint Dict observation space (``obs``, ``state``, ``action_mask``,
        ``alive``; its layout is checked once, by the algorithm's
        :meth:`~sb3_graphmarl.common.joint_off_policy.JointOffPolicyAlgorithm.prepare_env`)
    :param action_space: ``MultiDiscrete([A] * N)``
    :param lr_schedule: learning-rate schedule
    :param hidden_dim: agent network width (GRU size)
    :param coordination: name in ``COORDINATION_MODULES`` (``"none"``, ``"dicg"``, ``"gacg"``, ``"g2acg"``)
        or a :class:`~sb3_graphmarl.nn.base.CoordinationModule` subclass
    :param coordination_kwargs: keyword arguments of the coordination module
    :param coordination_input: ``"agent_input"`` (the module reads ``[obs, last action, agent id]``, as
        the released DICG/GACG code) or ``"obs"``
    :param mixer: ``"qmix"``, ``"vdn"`` or a mixer class built as ``cls(n_agents, state_dim, **mixer_kwargs)``
    :param mixer_kwargs: keyword arguments of the mixer
    :param obs_last_action: feed the previous action to the agents
    :param obs_agent_id: feed the agent index to the agents
    :param optimizer_class: optimizer (pymarl uses RMSprop, pymarl2 Adam)
    :param optimizer_kwargs: its keyword arguments; for RMSprop defaults to ``alpha=0.99, eps=1e-5``
    """

    #: seed of the random draws of stochastic modules in deterministic predictions
    DETERMINISTIC_NOISE_SEED: ClassVar[int] = 0

    def __init__(
        self,
        observation_space: spaces.Dict,
        action_space: spaces.MultiDiscrete,
        lr_schedule: Schedule,
        hidden_dim: int = 64,
        coordination: str | type[CoordinationModule] = "none",
        coordination_kwargs: dict[str, Any] | None = None,
        coordination_input: str = "agent_input",
        mixer: str | type[nn.Module] = "qmix",
        mixer_kwargs: dict[str, Any] | None = None,
        obs_last_action: bool = True,
        obs_agent_id: bool = True,
        optimizer_class: type[th.optim.Optimizer] = th.optim.RMSprop,
        optimizer_kwargs: dict[str, Any] | None = None,
    ) -> None:
        self.n_agents, self.obs_dim, self.n_actions = check_joint_spaces(
            observation_space, action_space, learner="GraphPolicy"
        )
        if optimizer_kwargs is None and optimizer_class is th.optim.RMSprop:
            optimizer_kwargs = dict(alpha=0.99, eps=1e-5)
        super().__init__(
            observation_space,
            action_space,
            optimizer_class=optimizer_class,
            optimizer_kwargs=optimizer_kwargs,
            normalize_images=False,
        )
        self.state_dim = observation_space["state"].shape[0]
        self.hidden_dim = hidden_dim
        self.coordination = coordination
        self.coordination_kwargs = dict(coordination_kwargs or {})
        self.coordination_input = coordination_input
        self.mixer_name = mixer
        self.mixer_kwargs = dict(mixer_kwargs or {})
        self.obs_last_action, self.obs_agent_id = obs_last_action, obs_agent_id
        self._build(lr_schedule)

    def _build(self, lr_schedule: Schedule) -> None:
        self.q_net = self.make_q_net()
        self.q_net_target = self.make_q_net()
        self.mixer = build_mixer(self.mixer_name, self.n_agents, self.state_dim, self.mixer_kwargs)
        self.mixer_target = build_mixer(self.mixer_name, self.n_agents, self.state_dim, self.mixer_kwargs)
        self.hard_update_targets()
        for target in (self.q_net_target, self.mixer_target):
            target.requires_grad_(False)
            target.train(False)
        self.optimizer = self.optimizer_class(
            self.online_parameters(), lr=lr_schedule(1), **self.optimizer_kwargs
        )

    def make_q_net(self) -> GraphQNetwork:
        return GraphQNetwork(
            self.obs_dim,
            self.n_agents,
            self.n_actions,
            resolve_coordination(self.coordination),
            self.coordination_kwargs,
            coordination_input=self.coordination_input,
            hidden_dim=self.hidden_dim,
            obs_last_action=self.obs_last_action,
            obs_agent_id=self.obs_agent_id,
        )

    @property
    def history_len(self) -> int:
        """How many recent observations the coordination module needs when acting."""
        return max(1, int(self.q_net.coordination.history_len))

    def online_parameters(self) -> list[nn.Parameter]:
        """Parameters trained by the optimizer (agent network, coordination module, mixer)."""
        return [*self.q_net.parameters(), *self.mixer.parameters()]

    def hard_update_targets(self) -> None:
        """Copy the online networks into the target networks."""
        self.q_net_target.load_state_dict(self.q_net.state_dict())
        self.mixer_target.load_state_dict(self.mixer.state_dict())

    def soft_update_targets(self, tau: float) -> None:
        """Polyak-average the online parameters into the targets (buffers are copied)."""
        with th.no_grad():
            for online, target in ((self.q_net, self.q_net_target), (self.mixer, self.mixer_target)):
                for param, target_param in zip(online.parameters(), target.parameters(), strict=True):
                    target_param.mul_(1.0 - tau).add_(param, alpha=tau)
                for buffer, target_buffer in zip(online.buffers(), target.buffers(), strict=True):
                    target_buffer.copy_(buffer)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        del data["normalize_images"]  # observations are used as they are
        data.update(
            lr_schedule=self._dummy_schedule,  # only used at construction; the optimizer state is saved apart
            hidden_dim=self.hidden_dim,
            coordination=self.coordination,
            coordination_kwargs=self.coordination_kwargs,
            coordination_input=self.coordination_input,
            mixer=self.mixer_name,
            mixer_kwargs=self.mixer_kwargs,
            obs_last_action=self.obs_last_action,
            obs_agent_id=self.obs_agent_id,
            optimizer_class=self.optimizer_class,
            optimizer_kwargs=self.optimizer_kwargs,
        )
        return data

    def set_training_mode(self, mode: bool) -> None:
        if mode == self.training == self.q_net.training == self.mixer.training:
            return  # called at every acting step: skip the walk over all submodules
        self.q_net.train(mode)
        self.mixer.train(mode)
        self.training = mode

    def initial_state(self, n_envs: int) -> GraphPolicyState:
        """The state at the start of an episode, on the policy's device: zero GRU state, no previous
        action, empty history (:data:`EPISODE_START`)."""
        device = self.device
        shapes = GraphPolicyState(
            hidden=(n_envs, self.n_agents, self.hidden_dim),
            last_action=(n_envs, self.n_agents),
            feature_history=(n_envs, self.history_len, self.n_agents, self.q_net.coordination_dim),
            alive_history=(n_envs, self.history_len, self.n_agents),
        )
        return GraphPolicyState(
            *(th.full(shape, value, device=device) for shape, value in zip(shapes, EPISODE_START, strict=True))
        )

    def start_episodes(
        self, state: GraphPolicyState | None, episode_start: np.ndarray | None, n_envs: int
    ) -> GraphPolicyState:
        """``state`` with the rows whose episode starts now reset (all rows when ``state`` is None).

        :param state: tensors on the policy's device (not modified)
        :param episode_start: ``(n_envs,)`` True where an episode starts
        :param n_envs: the number of envs of the observation
        """
        if state is None:
            return self.initial_state(n_envs)
        if len(state.hidden) != n_envs:
            raise ValueError(
                f"The recurrent state has {len(state.hidden)} rows but the observation has {n_envs} envs."
            )
        if episode_start is None:
            return state
        starting = np.asarray(episode_start, dtype=bool).reshape(n_envs)
        if not starting.any():
            return state
        rows = th.as_tensor(starting, device=state.hidden.device)
        return GraphPolicyState(
            *(
                part.masked_fill(rows.view(-1, *[1] * (part.dim() - 1)), value)
                for part, value in zip(state, EPISODE_START, strict=True)
            )
        )

    def _check_observation(self, observation: dict[str, np.ndarray]) -> bool:
        """Validate a joint observation; return whether it is batched over envs."""
        if not isinstance(observation, dict) or any(
            key not in observation for key in ("obs", "action_mask", "alive")
        ):
            raise ValueError(
                "GraphPolicy expects a joint observation dict with 'obs', 'action_mask' and 'alive' "
                f"(got {type(observation).__name__}); did you pass the (obs, info) tuple of reset()?"
            )
        obs = np.asarray(observation["obs"])
        if obs.shape[-2:] != (self.n_agents, self.obs_dim):
            raise ValueError(
                f"Observation 'obs' has shape {obs.shape}; this model was built for {self.n_agents} agents "
                f"with {self.obs_dim} features each."
            )
        check_finite_observation(observation, ("obs",))
        return obs.ndim == 3

    def observation_tensors(self, observation: dict[str, np.ndarray]) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
        """What acting reads of a joint observation (checked first), batched over envs, on the policy's device.

        :param observation: joint observation, batched over envs or for a single env
        :return: ``obs`` (float32), ``alive`` and ``action_mask`` (bool), each with a leading env axis
        :raises ValueError: for an observation of another layout or size, or holding NaN or inf
        """
        batch = (slice(None),) if self._check_observation(observation) else (None,)
        device = self.device  # a property that walks the parameters: read it once
        return (
            th.as_tensor(np.asarray(observation["obs"], dtype=np.float32)[batch], device=device),
            th.as_tensor(np.asarray(observation["alive"], dtype=bool)[batch], device=device),
            th.as_tensor(np.asarray(observation["action_mask"], dtype=bool)[batch], device=device),
        )

    def step_q_values(
        self, obs: th.Tensor, alive: th.Tensor, state: GraphPolicyState
    ) -> tuple[th.Tensor, GraphPolicyState]:
        """Per-agent Q-values of one step from ``state``; the history gets this step's features.

        :param obs: ``(n_envs, N, obs_dim)`` observations
        :param alive: ``(n_envs, N)`` bool
        :param state: the state before this step (already reset where an episode starts)
        :return: ``(n_envs, N, A)`` Q-values and the state after this step (``last_action`` not yet set)
        """
        obs = obs[:, None]
        last_action = state.last_action[:, None]
        features = self.q_net.coordination_features(obs, last_action)
        feature_history = th.cat([state.feature_history[:, 1:], features], dim=1)
        alive_history = th.cat([state.alive_history[:, 1:], alive[:, None]], dim=1)
        q_values, hidden = self.q_net.step(obs, last_action, feature_history, alive_history, state.hidden)
        return q_values, GraphPolicyState(hidden, state.last_action, feature_history, alive_history)

    def greedy_step(
        self,
        obs: th.Tensor,
        alive: th.Tensor,
        action_mask: th.Tensor,
        state: GraphPolicyState,
        deterministic: bool = False,
    ) -> tuple[th.Tensor, GraphPolicyState]:
        """Greedy joint actions of one step among the available ones, all on the policy's device.

        :param obs: ``(n_envs, N, obs_dim)`` (as :meth:`observation_tensors` gives them)
        :param alive: ``(n_envs, N)`` bool
        :param action_mask: ``(n_envs, N, A)`` bool
        :param state: the state before this step (already reset where an episode starts)
        :param deterministic: draw the random numbers of stochastic graph modules from a fixed seed
        :return: ``(n_envs, N)`` actions and the state after this step (``last_action``: these actions)
        """
        self.set_training_mode(False)
        with th.no_grad(), self._fixed_noise(deterministic):
            q_values, state = self.step_q_values(obs, alive, state)
            actions = masked_argmax(q_values, action_mask)
        return actions, state._replace(last_action=actions)

    def _fixed_noise(self, enabled: bool) -> contextlib.AbstractContextManager:
        """Draw any random numbers from a fixed seed (and leave the global generators untouched).

        Stochastic graph modules (GACG, G2ACG) sample their graph at every forward pass, as the
        reference code does at test time too; with a fixed draw, deterministic predictions are a
        pure function of the inputs, reproducible across calls, processes and save/load.
        """
        if not enabled:
            return contextlib.nullcontext()
        devices = [self.device.index or 0] if self.device.type == "cuda" else []
        stack = contextlib.ExitStack()
        stack.enter_context(th.random.fork_rng(devices=devices))
        th.manual_seed(self.DETERMINISTIC_NOISE_SEED)
        return stack

    def predict(  # type: ignore[override]
        self,
        observation: dict[str, np.ndarray],
        state: GraphPolicyState | tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, GraphPolicyState]:
        """Greedy joint actions among the available ones, in SB3's recurrent convention.

        :param observation: joint observation, batched over envs or for a single env
        :param state: the state returned by the previous call (None: every episode starts now)
        :param episode_start: ``(n_envs,)`` True where an episode starts (its state is reset)
        :param deterministic: draw the random numbers of stochastic graph modules from a fixed seed,
            so that the actions are a function of the inputs. Exploration is the algorithm's job.
        :return: ``(n_envs, N)`` actions (``(N,)`` for a single env) and the next state
        """
        obs, alive, action_mask = self.observation_tensors(observation)
        if state is not None:
            device = obs.device
            state = GraphPolicyState(*(th.as_tensor(part, device=device) for part in state))
        state = self.start_episodes(state, episode_start, len(obs))
        actions, state = self.greedy_step(obs, alive, action_mask, state, deterministic)
        numpy_actions = actions.cpu().numpy()
        state = state.numpy()
        if np.ndim(observation["obs"]) == 2:
            return numpy_actions[0], state
        return numpy_actions, state

    def _predict(self, observation: PyTorchObs, deterministic: bool = True) -> th.Tensor:
        """Greedy actions for the first step of an episode (no recurrent state)."""
        assert isinstance(observation, dict)
        obs, alive = observation["obs"].float(), observation["alive"].bool()
        q_values, _ = self.step_q_values(obs, alive, self.initial_state(len(obs)))
        return masked_argmax(q_values, observation["action_mask"].bool())
