"""MAAC: actor-attention-critic, the trainer of :mod:`~sb3_graphmarl.mahgac.soft_ac` with a flat
(single-level) multi-head attention critic over the other agents and an MLP actor."""

from __future__ import annotations

from typing import ClassVar

from stable_baselines3.common.policies import BasePolicy

from sb3_graphmarl.mahgac.policies import MAACPolicy
from sb3_graphmarl.mahgac.soft_ac import MultiAgentSoftAC


class MAAC(MultiAgentSoftAC):
    """Multi-actor-attention-critic (Iqbal & Sha, 2019) on the joint layout.

    The trainer, its losses and its defaults (MAAC's training-script values) are those of
    :class:`~sb3_graphmarl.mahgac.soft_ac.MultiAgentSoftAC` (see it for the parameters); the networks are
    ``"AttentionPolicy"`` (:class:`~sb3_graphmarl.mahgac.policies.MAACPolicy`): the actor reads each
    agent's flat observation, and the critic, from the same observations, attends over the other agents'
    (observation, action) embeddings in one level, without entity groups.
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"AttentionPolicy": MAACPolicy}
