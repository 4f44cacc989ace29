"""Bases of the team learners on the per-step joint replay (:class:`~sb3_graphmarl.mahgac.buffers.JointReplayBuffer`):
the soft actor-critics, MADDPG and DGN.

:class:`JointTransitionAlgorithm` builds the replay so that it stores only the observation keys the policy
reads, with what a subclass adds to its options (:meth:`~JointTransitionAlgorithm.replay_options`), and
accepts a replay of one team transition per env at the least. :class:`JointActorCritic` adds what the
actor-critics share: the actor, the critic and their target copies taken from the policy, their Polyak
update, their optimizers, and what saving leaves out and keeps.
"""

from __future__ import annotations

from typing import Any, ClassVar

import torch as th
from stable_baselines3.common.utils import polyak_update

from sb3_graphmarl.common.joint_off_policy import JointOffPolicyAlgorithm
from sb3_graphmarl.mahgac.buffers import JointReplayBuffer


class JointTransitionAlgorithm(JointOffPolicyAlgorithm):
    """:class:`~sb3_graphmarl.common.joint_off_policy.JointOffPolicyAlgorithm` on the per-step joint replay
    (the constructor's parameters are its)."""

    replay_buffer_family: ClassVar[type[JointReplayBuffer]] = JointReplayBuffer

    def replay_options(self) -> dict[str, Any]:
        """Options of the joint replay beyond the stored keys (the soft actor-critics' reward scaling);
        ``replay_buffer_kwargs`` override them."""
        return {}

    def _setup_model(self) -> None:
        if self.replay_buffer_class is None:
            self.replay_buffer_class = JointReplayBuffer  # type: ignore[assignment]
        joint_replay = issubclass(self.replay_buffer_class, JointReplayBuffer)  # type: ignore[arg-type]
        if self.replay_buffer is None and joint_replay:
            # SB3 gives a replay only replay_buffer_kwargs; the joint one also takes the keys the networks
            # read (the others need no memory), so it is made here and SB3 keeps it.
            stored_observation_keys = self.policy_class.stored_observation_keys  # type: ignore[attr-defined]
            options = {
                "observation_keys": stored_observation_keys(self.observation_space),
                "discount": self.gamma,
                **self.replay_options(),
                **self.replay_buffer_kwargs,
            }
            self.replay_buffer = self.replay_buffer_class(  # type: ignore[assignment]
                self.buffer_size,
                self.observation_space,
                self.action_space,
                device=self.device,
                n_envs=self.n_envs,
                **options,
            )
        super()._setup_model()

    def _smallest_replay(self, batch_size: int, n_envs: int) -> tuple[int, str]:
        # Every step stores one transition per env (SB3 would silently grow a smaller replay to that);
        # batches are drawn with replacement.
        return n_envs, f"one team transition of each of {n_envs} envs"


class JointActorCritic(JointTransitionAlgorithm):
    """:class:`JointTransitionAlgorithm` whose policy holds ``actor``, ``critic``, ``actor_target`` and
    ``critic_target``, each network with its own optimizer."""

    def _setup_model(self) -> None:
        super()._setup_model()
        self.actor = self.policy.actor
        self.critic = self.policy.critic
        self.actor_target = self.policy.actor_target
        self.critic_target = self.policy.critic_target

    def _update_targets(self) -> None:
        polyak_update(self.critic.parameters(), self.critic_target.parameters(), self.tau)
        polyak_update(self.actor.parameters(), self.actor_target.parameters(), self.tau)

    def _optimizers(self) -> list[th.optim.Optimizer]:
        return [self.actor.optimizer, self.critic.optimizer]

    def _excluded_save_params(self) -> list[str]:
        return super()._excluded_save_params() + ["actor", "critic", "actor_target", "critic_target"]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        return ["policy", "actor.optimizer", "critic.optimizer"], []
