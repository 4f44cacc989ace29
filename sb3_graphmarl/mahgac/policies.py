"""Policies of the centralised soft actor-critics :class:`~sb3_graphmarl.mahgac.MAHGAC` and
:class:`~sb3_graphmarl.mahgac.MAAC`, on the joint layout (one observation ``Dict`` per team).

Both hold a **shared actor** ``pi(a_i | o_i)`` (one network for every agent, reading only the agent's own
observation, so execution is decentralised) and a **shared centralised critic** ``Q_i(o, a)`` that, for
every agent ``i`` at once, returns the values of all of ``i``'s actions given the other agents' actions:
``Q_i(o, (., a_-i))``, shape ``(batch, N, A)``. One critic pass therefore gives both ``Q_i(o, a)`` and
the counterfactual baseline ``sum_a' pi(a'|o_i) Q_i(o, (a', a_-i))``.

* :class:`MAHGACPolicy` (alias ``"HGATPolicy"``): HGAT actor over the agent's entity graph
  (:class:`~sb3_graphmarl.common.extractors.HGATExtractor`), and an HGAT critic whose ego query is the
  agent's observation and whose groups are the other agents' (observation, action) embeddings
  (``teammates``) plus the non-agent groups of the agent's entity graph (landmarks, prey, obstacles).
* :class:`MAACPolicy` (alias ``"AttentionPolicy"``): MAAC's MLP actor and flat (single-level)
  multi-head attention critic over the other agents' (observation, action) embeddings, both reading the
  same per-agent observation.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Sequence
from typing import Any, ClassVar

import numpy as np
import torch as th
import torch.nn.functional as F
from gymnasium import spaces
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor, create_mlp
from stable_baselines3.common.type_aliases import PyTorchObs, Schedule
from torch import nn

from sb3_graphmarl.common.extractors import (
    GlobalStateExtractor,
    HGATExtractor,
    fixed_group_ids,
    fixed_slot_groups,
)
from sb3_graphmarl.common.joint_layout import with_agent_ids
from sb3_graphmarl.common.joint_policy import CORE_OBSERVATION_KEYS, JointPolicy, sample_or_argmax
from sb3_graphmarl.nn.graph import masked_softmax
from sb3_graphmarl.nn.hgat import ENTITY_GROUPS, HGAT, attention_logit_penalty

#: Keys of the per-agent entity graph (MPE tasks, ``graphmarl_envs.mpe.graph``).
ENTITY_KEYS = ("entities", "entity_mask", "entity_group")
#: Logit given to unavailable actions: ``exp`` underflows to an exact 0, and ``0 * logit`` stays finite.
MASKED_LOGIT = -1e9


def holds_entity_graph(observation_space: spaces.Dict) -> bool:
    """Whether the joint observation holds every agent's entity graph (all of :data:`ENTITY_KEYS`)."""
    return all(key in observation_space.spaces for key in ENTITY_KEYS)


def agent_observation_space(observation_space: spaces.Dict, keys: tuple[str, ...]) -> spaces.Dict:
    """The observation space of one agent: the joint ``keys`` without their leading agent axis.

    :param observation_space: the joint observation space
    :param keys: keys to keep
    :return: per-agent ``Dict`` of ``Box`` es (float32, as the actor reads them)
    """
    per_agent = {}
    for key in keys:
        space = observation_space[key]
        per_agent[key] = spaces.Box(space.low.min(axis=0), space.high.max(axis=0), dtype=np.float32)
    return spaces.Dict(per_agent)


def mask_logits(logits: th.Tensor, action_mask: th.Tensor) -> th.Tensor:
    """:param logits: ``(..., A)`` raw logits
    :param action_mask: ``(..., A)`` bool, True where the action is available
    :return: the logits with unavailable actions at :data:`MASKED_LOGIT`
    """
    return logits.masked_fill(~action_mask, MASKED_LOGIT)


def state_action_nodes(obs: th.Tensor, actions: th.Tensor, alive: th.Tensor, n_actions: int) -> th.Tensor:
    """``[o_j || onehot(a_j)]`` for every agent (a dead agent's action part is zero).

    :param obs: ``(B, N, d)``
    :param actions: ``(B, N)`` long
    :param alive: ``(B, N)`` bool
    :param n_actions: ``A``
    :return: ``(B, N, d + A)``
    """
    one_hot = F.one_hot(actions.long(), n_actions).to(obs.dtype) * alive.unsqueeze(-1).to(obs.dtype)
    return th.cat([obs, one_hot], dim=-1)


def agent_inputs(obs: dict[str, th.Tensor], keys: tuple[str, ...]) -> th.Tensor:
    """``(B, N, d)``: each agent's entries ``keys`` of the prepared joint observations, flattened and
    concatenated (as float), the layout :class:`~sb3_graphmarl.common.extractors.GlobalStateExtractor`
    reads one agent's observation in."""
    if keys == ("obs",):
        return obs["obs"]
    return th.cat([obs[key].flatten(2).float() for key in keys], dim=-1)


def others_visible(alive: th.Tensor) -> th.Tensor:
    """``(B, N, N)`` bool: query ``i`` sees agent ``j`` when ``j != i`` and ``j`` is alive."""
    n_agents = alive.shape[1]
    not_self = ~th.eye(n_agents, dtype=th.bool, device=alive.device)
    return alive.unsqueeze(1) & not_self


class HGATCritic(nn.Module):
    """Centralised critic ``Q_i(o, (., a_-i))`` of every agent through hierarchical graph attention.

    Agent ``i``'s entity set: its observation ``o_i`` (ego, group ``self``); the other live agents'
    ``[o_j || onehot(a_j)]`` (group ``teammate_group``); and, when the observation has an entity graph,
    the real entities of ``i``'s graph outside the self and teammate groups (landmarks, prey, obstacles).

    :param obs_dim: per-agent observation size ``d``
    :param n_actions: ``A``
    :param entity_dim: features per entity of the entity graph, or None without one
    :param n_groups: number of entity groups (ids ``0..G-1``, 0 being ``self``)
    :param teammate_group: group id of the other agents' nodes
    :param hidden_dim: HGAT embedding size
    :param n_heads: attention heads
    :param combine: HGAT output, ``"concat"`` or ``"residual"``
    :param activation_fn: non-linearity
    :param net_arch: hidden layers of the Q head
    :param entity_groups: group ids the entity graph can hold (default: all); with the teammate group
        they are the HGAT's groups (see :class:`~sb3_graphmarl.nn.hgat.HGAT`). Without an entity graph
        the only group is the teammates'.
    :param n_agent_ids: append a one-hot agent id of this size to the Q head's input (0: none)
    :param entity_slot_groups: the group of every slot of an agent's entity graph, when the observation
        space fixes them (as the MPE tasks do): each group then reads its own slots only. None: any slot
        may hold any group, and each group scores every slot, masked to its members
    """

    def __init__(
        self,
        obs_dim: int,
        n_actions: int,
        entity_dim: int | None = None,
        n_groups: int = len(ENTITY_GROUPS),
        teammate_group: int = 1,
        hidden_dim: int = 128,
        n_heads: int = 4,
        combine: str = "concat",
        activation_fn: type[nn.Module] = nn.LeakyReLU,
        net_arch: list[int] | None = None,
        entity_groups: Sequence[int] | None = None,
        n_agent_ids: int = 0,
        entity_slot_groups: Sequence[int] | None = None,
    ) -> None:
        super().__init__()
        if not 0 < teammate_group < n_groups:
            raise ValueError(
                f"teammate_group={teammate_group} must be a non-self group id in [1, {n_groups})"
            )
        self.n_actions = n_actions
        self.teammate_group = teammate_group
        width = max(obs_dim + n_actions, entity_dim or 0)
        if entity_dim is None:
            groups: Sequence[int] = (teammate_group,)  # HGAT adds the self group
        else:
            groups = range(n_groups) if entity_groups is None else (*entity_groups, teammate_group)
        self.hgat = HGAT(
            width,
            n_groups,
            hidden_dim,
            n_heads,
            self_group=0,
            combine=combine,  # type: ignore[arg-type]
            activation_fn=activation_fn,
            groups=groups,
        )
        self.private_slots: slice | list[int] | None = None
        self.private_slot_groups: tuple[int, ...] = ()
        if entity_dim is not None and entity_slot_groups is not None:
            private = [
                slot for slot, group in enumerate(entity_slot_groups) if group not in (0, teammate_group)
            ]
            if private and private == list(range(private[0], private[-1] + 1)):
                self.private_slots = slice(private[0], private[-1] + 1)  # a view, no copy
            else:
                self.private_slots = private
            self.private_slot_groups = tuple(int(entity_slot_groups[slot]) for slot in private)
        self.n_agent_ids = n_agent_ids
        self.q_head = nn.Sequential(
            *create_mlp(self.hgat.output_dim + n_agent_ids, n_actions, net_arch or [hidden_dim], activation_fn)
        )

    def forward(
        self, obs: dict[str, th.Tensor], actions: th.Tensor, return_logit_penalty: bool = False
    ) -> th.Tensor | tuple[th.Tensor, th.Tensor]:
        """:param obs: prepared joint observations (see :meth:`MultiAgentSoftACPolicy.prepare_observations`)
        :param actions: ``(B, N)`` joint actions
        :param return_logit_penalty: also return the attention-logit penalty
            (:func:`~sb3_graphmarl.nn.hgat.attention_logit_penalty`, both levels)
        :return: ``(B, N, A)`` values of each agent's actions given the others' ``actions`` (and the penalty)
        """
        alive = obs["alive"]
        nodes = state_action_nodes(obs["obs"], actions, alive, self.n_actions)
        private = private_mask = private_group = None
        if "entities" in obs:
            if self.private_slots is not None:  # the slots outside the self and teammate groups, fixed
                private = obs["entities"][:, :, self.private_slots]
                private_mask = obs["entity_mask"][:, :, self.private_slots]
                private_group = self.private_slot_groups
            else:
                group = obs["entity_group"]
                private, private_group = obs["entities"], group
                private_mask = obs["entity_mask"] & (group != self.hgat.self_group) & (group != self.teammate_group)
        output = self.hgat.node_wise(
            obs["obs"],
            nodes,
            others_visible(alive),
            self.teammate_group,
            private,
            private_mask,
            private_group,
            return_logit_penalty=return_logit_penalty,
        )
        features, penalty = output if return_logit_penalty else (output, None)
        q_values = self.q_head(with_agent_ids(features, self.n_agent_ids))
        return q_values if penalty is None else (q_values, penalty)


class AttentionCritic(nn.Module):
    """MAAC's centralised critic: each agent's encoded observation attends, with several heads, over the
    other live agents' encoded ``[o_j || onehot(a_j)]`` (bias-free selector and key maps, value map with a
    non-linearity, logits scaled by ``1/sqrt(d_k)``); ``Q_i = MLP([s_i || x_i])``.

    :param obs_dim: per-agent observation size ``d``
    :param n_actions: ``A``
    :param hidden_dim: embedding size
    :param n_heads: attention heads; ``hidden_dim`` must be divisible by it
    :param activation_fn: non-linearity
    :param net_arch: hidden layers of the Q head
    :param n_agent_ids: append a one-hot agent id of this size to the Q head's input (0: none)
    :param input_keys: the per-agent observation keys an agent's ``o_i`` is made of, each flattened and
        concatenated in this order (``obs_dim`` is their total size)
    """

    def __init__(
        self,
        obs_dim: int,
        n_actions: int,
        hidden_dim: int = 128,
        n_heads: int = 4,
        activation_fn: type[nn.Module] = nn.LeakyReLU,
        net_arch: list[int] | None = None,
        n_agent_ids: int = 0,
        input_keys: tuple[str, ...] = ("obs",),
    ) -> None:
        super().__init__()
        if hidden_dim % n_heads != 0:
            raise ValueError(f"hidden_dim={hidden_dim} must be divisible by n_heads={n_heads}")
        self.input_keys = tuple(input_keys)
        self.n_actions, self.n_heads, self.head_dim = n_actions, n_heads, hidden_dim // n_heads
        self.state_encoder = nn.Sequential(nn.Linear(obs_dim, hidden_dim), activation_fn())
        self.state_action_encoder = nn.Sequential(nn.Linear(obs_dim + n_actions, hidden_dim), activation_fn())
        self.selector = nn.Linear(hidden_dim, hidden_dim, bias=False)
        self.key = nn.Linear(hidden_dim, hidden_dim, bias=False)
        self.value = nn.Sequential(nn.Linear(hidden_dim, hidden_dim), activation_fn())
        self.n_agent_ids = n_agent_ids
        self.q_head = nn.Sequential(
            *create_mlp(2 * hidden_dim + n_agent_ids, n_actions, net_arch or [hidden_dim], activation_fn)
        )

    def _heads(self, x: th.Tensor) -> th.Tensor:
        batch, n_agents = x.shape[:2]
        return x.view(batch, n_agents, self.n_heads, self.head_dim).transpose(1, 2)  # (B, H, N, d_k)

    def forward(
        self, obs: dict[str, th.Tensor], actions: th.Tensor, return_logit_penalty: bool = False
    ) -> th.Tensor | tuple[th.Tensor, th.Tensor]:
        """:param obs: prepared joint observations
        :param actions: ``(B, N)`` joint actions
        :param return_logit_penalty: also return :func:`logit_penalty` of the attention logits
        :return: ``(B, N, A)`` values of each agent's actions given the others' ``actions`` (and the penalty)
        """
        alive = obs["alive"]
        inputs = agent_inputs(obs, self.input_keys)
        states = self.state_encoder(inputs)
        embeddings = self.state_action_encoder(state_action_nodes(inputs, actions, alive, self.n_actions))
        query, key, value = (
            self._heads(self.selector(states)),
            self._heads(self.key(embeddings)),
            self._heads(self.value(embeddings)),
        )
        logits = query @ key.transpose(-1, -2) / math.sqrt(self.head_dim)  # (B, H, N, N)
        visible = others_visible(alive).unsqueeze(1)
        weights = masked_softmax(logits, visible)
        context = (weights @ value).transpose(1, 2).flatten(2)  # (B, N, d)
        q_values = self.q_head(with_agent_ids(th.cat([states, context], dim=-1), self.n_agent_ids))
        if not return_logit_penalty:
            return q_values
        return q_values, attention_logit_penalty([(logits, visible)], self.n_heads)


class SharedActor(nn.Module):
    """``pi(a_i | o_i)`` shared by all agents: a features extractor over the agent's own observation,
    an MLP and masked logits.

    :param features_extractor: per-agent features extractor
    :param observation_keys: the joint observation keys it reads (one row per agent)
    :param n_actions: ``A``
    :param net_arch: hidden layers after the extractor
    :param activation_fn: their non-linearity
    :param n_agent_ids: append a one-hot agent id of this size to the extracted features (0: none)
    """

    def __init__(
        self,
        features_extractor: BaseFeaturesExtractor,
        observation_keys: tuple[str, ...],
        n_actions: int,
        net_arch: list[int],
        activation_fn: type[nn.Module],
        n_agent_ids: int = 0,
    ) -> None:
        super().__init__()
        self.features_extractor = features_extractor
        self.observation_keys = observation_keys
        self.n_agent_ids = n_agent_ids
        self.head = nn.Sequential(
            *create_mlp(features_extractor.features_dim + n_agent_ids, n_actions, net_arch, activation_fn)
        )

    def raw_logits(self, obs: dict[str, th.Tensor]) -> th.Tensor:
        """:param obs: prepared joint observations (agent axis 1)
        :return: ``(B, N, A)`` logits before the action mask
        """
        batch, n_agents = obs["obs"].shape[:2]
        # Agents become batch rows: the extractor sees one agent's observation per row (float, as SB3 feeds it).
        agent_obs = {key: obs[key].flatten(0, 1).float() for key in self.observation_keys}
        features = self.features_extractor(agent_obs).view(batch, n_agents, -1)
        return self.head(with_agent_ids(features, self.n_agent_ids))

    def forward(self, obs: dict[str, th.Tensor]) -> th.Tensor:
        """:param obs: prepared joint observations (agent axis 1)
        :return: ``(B, N, A)`` masked logits
        """
        return mask_logits(self.raw_logits(obs), obs["action_mask"])


class MultiAgentSoftACPolicy(JointPolicy):
    """Shared actor, shared centralised critic and their target networks, for the joint layout.

    Subclasses choose the networks in :meth:`make_actor_extractor` and :meth:`make_critic`.

    :param observation_space: joint observation space (``obs``, ``action_mask``, ``alive``, optional
        entity graph)
    :param action_space: ``MultiDiscrete([A] * N)``
    :param lr_schedule: learning-rate schedule (actor and critic)
    :param net_arch: hidden layers of the actor head after its extractor
    :param activation_fn: non-linearity of the heads
    :param features_extractor_class: the actor's per-agent extractor (default: the subclass's)
    :param features_extractor_kwargs: its kwargs
    :param critic_kwargs: kwargs of the critic network
    :param critic_weight_decay: Adam weight decay of the critic
    :param optimizer_class: optimizer of actor and critic
    :param optimizer_kwargs: its kwargs
    :param agent_id: give the shared actor and critic heads each agent's one-hot id, so that agents in the
        same situation can take different roles (e.g. which slot of a formation to fill)
    """

    #: the actor's extractor when none is given
    default_extractor_class: type[BaseFeaturesExtractor]
    learner: ClassVar[str] = "Each soft actor-critic (MAHGAC, MAAC, G2ANet)"
    online_networks: ClassVar[tuple[str, ...]] = ("actor", "critic")

    def __init__(
        self,
        observation_space: spaces.Dict,
        action_space: spaces.MultiDiscrete,
        lr_schedule: Schedule,
        net_arch: list[int] | None = None,
        activation_fn: type[nn.Module] = nn.LeakyReLU,
        features_extractor_class: type[BaseFeaturesExtractor] | None = None,
        features_extractor_kwargs: dict[str, Any] | None = None,
        critic_kwargs: dict[str, Any] | None = None,
        critic_weight_decay: float = 1e-3,
        optimizer_class: type[th.optim.Optimizer] = th.optim.Adam,
        optimizer_kwargs: dict[str, Any] | None = None,
        agent_id: bool = True,
    ) -> None:
        self.agent_id = agent_id
        super().__init__(
            observation_space,
            action_space,
            per_agent_keys=ENTITY_KEYS,
            features_extractor_class=features_extractor_class or self.default_extractor_class,
            features_extractor_kwargs=features_extractor_kwargs,
            optimizer_class=optimizer_class,
            optimizer_kwargs=optimizer_kwargs,
        )
        self.has_entity_graph = holds_entity_graph(observation_space)
        self.net_arch = [128] if net_arch is None else list(net_arch)
        self.activation_fn = activation_fn
        self.critic_kwargs = dict(critic_kwargs or {})
        self.critic_weight_decay = critic_weight_decay
        self._build(lr_schedule)

    @classmethod
    def stored_observation_keys(cls, observation_space: spaces.Dict) -> tuple[str, ...]:
        """The joint observation keys the networks built for ``observation_space`` read (what a replay
        buffer has to store), known before they are built."""
        return CORE_OBSERVATION_KEYS + (ENTITY_KEYS if holds_entity_graph(observation_space) else ())

    @property
    def observation_keys(self) -> tuple[str, ...]:
        """The joint observation keys the networks read (what a replay buffer has to store)."""
        return self.stored_observation_keys(self.observation_space)  # type: ignore[arg-type]

    @property
    def actor_observation_keys(self) -> tuple[str, ...]:
        """The joint observation keys the actor reads: ``obs`` and, where present, the entity graph."""
        return ("obs",) + (ENTITY_KEYS if self.has_entity_graph else ())

    def agent_observation_space(self) -> spaces.Dict:
        """Per-agent observation space of the actor (its keys without the agent axis)."""
        return agent_observation_space(self.observation_space, self.actor_observation_keys)  # type: ignore[arg-type]

    @property
    def n_agent_ids(self) -> int:
        """Width of the one-hot agent id the heads read (0 without ``agent_id``)."""
        return self.n_agents if self.agent_id else 0

    def make_actor_extractor(self) -> BaseFeaturesExtractor:
        """:return: the actor's per-agent features extractor"""
        return self.features_extractor_class(self.agent_observation_space(), **self.features_extractor_kwargs)

    def make_critic(self) -> nn.Module:
        """The centralised critic.

        :return: a module mapping ``(prepared obs, (B, N) actions)`` to ``(B, N, A)`` values;
            with ``return_logit_penalty=True`` it also returns its attention-logit penalty (needed when the
            trainer's ``attention_logit_reg`` is positive)
        """
        raise NotImplementedError

    def _build(self, lr_schedule: Schedule) -> None:
        self.actor = SharedActor(
            self.make_actor_extractor(),
            self.actor_observation_keys,
            self.n_actions,
            self.net_arch,
            self.activation_fn,
            self.n_agent_ids,
        )
        self.critic = self.make_critic()
        self.actor_target = copy.deepcopy(self.actor)
        self.critic_target = copy.deepcopy(self.critic)
        for target in (self.actor_target, self.critic_target):
            target.requires_grad_(False)
            target.train(False)
        self.actor.optimizer = self.optimizer_class(
            self.actor.parameters(), lr=lr_schedule(1), **self.optimizer_kwargs
        )
        critic_optimizer_kwargs = {"weight_decay": self.critic_weight_decay, **self.optimizer_kwargs}
        self.critic.optimizer = self.optimizer_class(
            self.critic.parameters(), lr=lr_schedule(1), **critic_optimizer_kwargs
        )

    def prepare_observations(self, obs: PyTorchObs) -> dict[str, th.Tensor]:
        """Joint observations as the networks read them: features float32, masks bool, groups long.

        :param obs: a ``Dict`` of tensors with a batch axis
        :return: the keys of :attr:`observation_keys`
        """
        prepared = super().prepare_observations(obs)
        if self.has_entity_graph:
            prepared["entities"] = obs["entities"].float()
            prepared["entity_mask"] = obs["entity_mask"] != 0
            prepared["entity_group"] = (
                obs["entity_group"].round().long()
                if obs["entity_group"].is_floating_point()
                else obs["entity_group"].long()
            )
        return prepared

    def action_logits(self, obs: dict[str, th.Tensor], target: bool = False) -> th.Tensor:
        """:param obs: prepared joint observations
        :param target: use the target actor
        :return: ``(B, N, A)`` masked logits
        """
        return (self.actor_target if target else self.actor)(obs)

    def _predict(self, observation: PyTorchObs, deterministic: bool = False) -> th.Tensor:
        return sample_or_argmax(self.action_logits(self.prepare_observations(observation)), deterministic)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(
            net_arch=self.net_arch,
            activation_fn=self.activation_fn,
            features_extractor_class=self.features_extractor_class,
            features_extractor_kwargs=self.features_extractor_kwargs,
            critic_kwargs=self.critic_kwargs,
            critic_weight_decay=self.critic_weight_decay,
            agent_id=self.agent_id,
        )
        return data


class MAHGACPolicy(MultiAgentSoftACPolicy):
    """HGAT actor and HGAT centralised critic (MAHGAC); alias ``"HGATPolicy"`` of MAHGAC.

    The actor's :class:`~sb3_graphmarl.common.extractors.HGATExtractor` reads the agent's entity graph
    (``entities``, ``entity_mask``, ``entity_group``). Without one in the observation it needs a
    ``flat_layout`` in ``features_extractor_kwargs`` to split the flat observation into entities; by
    default the whole observation is then the ego entity, and the actor's HGAT reduces to an MLP encoder
    (the critic still attends over the other agents).

    The actor's HGAT defaults to ``combine="residual"`` (``LayerNorm(h_i + c_i)``), which keeps the
    feature scale fixed (``features_extractor_kwargs=dict(combine="concat")`` restores the concatenation);
    the critic's to ``"concat"``.

    :param critic_kwargs: kwargs of :class:`HGATCritic` (``hidden_dim``, ``n_heads``, ``combine``,
        ``teammate_group``, ``net_arch``, ...)
    """

    default_extractor_class = HGATExtractor

    def make_actor_extractor(self) -> BaseFeaturesExtractor:
        kwargs = dict(self.features_extractor_kwargs)
        if issubclass(self.features_extractor_class, HGATExtractor):
            # Layer-normalised features keep the logits' scale in check: with the raw concatenation the
            # small, nearly state-independent initial features let the policy collapse onto one action.
            kwargs.setdefault("combine", "residual")
            if not self.has_entity_graph:
                kwargs.setdefault("flat_layout", [("self", 1, self.obs_dim)])
                kwargs.setdefault("flat_key", "obs")
        return self.features_extractor_class(self.agent_observation_space(), **kwargs)

    def make_critic(self) -> nn.Module:
        kwargs: dict[str, Any] = {"activation_fn": self.activation_fn, "n_agent_ids": self.n_agent_ids}
        if self.has_entity_graph:
            kwargs["entity_dim"] = self.observation_space["entities"].shape[-1]  # type: ignore[index]
            kwargs["entity_groups"] = fixed_group_ids(self.observation_space["entity_group"])  # type: ignore[index]
            kwargs["entity_slot_groups"] = fixed_slot_groups(self.agent_observation_space()["entity_group"])
        kwargs.update(self.critic_kwargs)
        return HGATCritic(self.obs_dim, self.n_actions, **kwargs)


class MAACPolicy(MultiAgentSoftACPolicy):
    """MAAC's networks: an MLP actor over the agent's flat observation (two hidden layers of 128 and the
    output layer) and the flat attention critic :class:`AttentionCritic`; alias ``"AttentionPolicy"``.
    As in MAAC, the critic encodes each agent's observation as that agent's actor reads it: the actor
    extractor's ``keys`` (``features_extractor_kwargs=dict(keys=(...))``; default ``("obs",)``).

    :param critic_kwargs: kwargs of :class:`AttentionCritic` (``hidden_dim``, ``n_heads``, ``net_arch``)
    """

    default_extractor_class = GlobalStateExtractor

    def __init__(
        self,
        *args: Any,
        net_arch: list[int] | None = None,
        features_extractor_kwargs: dict[str, Any] | None = None,
        **kwargs: Any,
    ) -> None:
        extractor_kwargs = {
            "keys": ("obs",),
            "features_dim": 128,
            "hidden_dim": 128,
            "activation_fn": nn.LeakyReLU,
        }
        extractor_kwargs.update(features_extractor_kwargs or {})
        super().__init__(
            *args,
            net_arch=[] if net_arch is None else net_arch,
            features_extractor_kwargs=extractor_kwargs,
            **kwargs,
        )

    def make_critic(self) -> nn.Module:
        # MAAC's critic encodes each agent's observation as that agent's actor reads it.
        kwargs: dict[str, Any] = {
            "activation_fn": self.activation_fn,
            "n_agent_ids": self.n_agent_ids,
            "input_keys": tuple(self.features_extractor_kwargs.get("keys", ("obs",))),
        }
        kwargs.update(self.critic_kwargs)
        space = self.agent_observation_space()
        missing = [key for key in kwargs["input_keys"] if key not in space.spaces]
        if missing:
            raise KeyError(f"the critic's input keys {list(kwargs['input_keys'])} name {missing}, not in {list(space.spaces)}")
        input_dim = sum(int(np.prod(space[key].shape)) for key in kwargs["input_keys"])
        return AttentionCritic(input_dim, self.n_actions, **kwargs)
