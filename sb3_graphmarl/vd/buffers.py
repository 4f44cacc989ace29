"""Episode replay for recurrent value-decomposition agents on the joint multi-agent layout.

SB3's replay buffers keep single transitions per env slot; recurrent agents and a mixer need whole
joint episodes. :class:`EpisodeReplayBuffer` keeps one ragged record per finished episode (its exact
length, no padding) and pads only the episodes of a sampled batch.
"""

from __future__ import annotations

from collections import deque
from typing import Any, NamedTuple

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import BaseBuffer
from stable_baselines3.common.vec_env import VecNormalize

from sb3_graphmarl.adapters.layout import JOINT_KEYS, check_joint_spaces
from sb3_graphmarl.common.finite import check_finite_batch


class EpisodeBatch(NamedTuple):
    """A batch of B episodes padded to the longest one (T transitions, T + 1 observations). A sampled
    batch holds its episodes longest first, so the recurrent unroll skips the padding without a gather.

    :param obs: ``(B, T + 1, N, obs_dim)`` float; row ``t`` is the observation before action ``t``,
        row ``T`` of an episode of length ``T`` is its last (terminal or truncated) observation
    :param state: ``(B, T + 1, state_dim)`` float
    :param action_mask: ``(B, T + 1, N, A)`` bool (padding rows allow every action)
    :param alive: ``(B, T + 1, N)`` bool (False on padding rows)
    :param actions: ``(B, T, N)`` long
    :param rewards: ``(B, T)`` float
    :param terminated: ``(B, T)`` float, 1 at the last transition of an episode that ended inside
        the MDP (0 when it was cut by the time limit, so the target bootstraps)
    :param filled: ``(B, T)`` float, 1 where the transition exists
    """

    obs: th.Tensor
    state: th.Tensor
    action_mask: th.Tensor
    alive: th.Tensor
    actions: th.Tensor
    rewards: th.Tensor
    terminated: th.Tensor
    filled: th.Tensor


class Episode(NamedTuple):
    """One finished episode of length ``L``, stored exactly and without padding.

    Agents that are out of the episode observe all zeros; only the non-zero observation rows are kept
    (``obs`` rebuilds the full array).

    :param obs_rows: ``(K, obs_dim)`` float32, the non-zero per-agent observation rows in (step, agent) order
    :param obs_present: ``(L + 1, N)`` bool, where those rows belong
    :param state: ``(L + 1, state_dim)`` float32
    :param action_mask: ``(L + 1, N, A)`` bool
    :param alive: ``(L + 1, N)`` bool
    :param actions: ``(L, N)`` smallest integer type that holds ``A - 1``
    :param rewards: ``(L,)`` float32
    :param terminated: whether the episode ended inside the MDP (False for a time-limit truncation)
    """

    obs_rows: np.ndarray
    obs_present: np.ndarray
    state: np.ndarray
    action_mask: np.ndarray
    alive: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    terminated: bool

    @property
    def length(self) -> int:
        return len(self.rewards)

    @property
    def obs(self) -> np.ndarray:
        """``(L + 1, N, obs_dim)`` float32 observations (zeros where no row is stored)."""
        obs = np.zeros((*self.obs_present.shape, self.obs_rows.shape[1]), dtype=np.float32)
        obs[self.obs_present] = self.obs_rows
        return obs

    @property
    def nbytes(self) -> int:
        return sum(getattr(self, name).nbytes for name in self._fields if name != "terminated")


class EpisodeReplayBuffer(BaseBuffer):
    """Replay buffer of whole joint episodes, fed transition by transition through SB3's ``add``.

    Each env slot accumulates its current episode; when the slot reports ``done`` the episode is
    closed with its last observation (``next_obs``, which SB3 takes from ``terminal_observation``)
    and ``TimeLimit.truncated`` decides whether it terminated or was truncated. Finished episodes
    are kept in a FIFO of at most ``buffer_size`` episodes, each at its exact length (and without the
    all-zero observation rows of agents that are out of the episode).

    :param buffer_size: maximum number of stored episodes
    :param observation_space: the joint Dict observation space (its layout is checked once, by the
        algorithm's :meth:`~sb3_graphmarl.common.joint_off_policy.JointOffPolicyAlgorithm.prepare_env`)
    :param action_space: ``MultiDiscrete([A] * N)``
    :param device: where sampled batches are placed
    :param n_envs: number of parallel env slots feeding the buffer
    :param optimize_memory_usage: not supported (episodes are already stored without duplication)
    """

    def __init__(
        self,
        buffer_size: int,
        observation_space: spaces.Dict,
        action_space: spaces.MultiDiscrete,
        device: th.device | str = "auto",
        n_envs: int = 1,
        optimize_memory_usage: bool = False,
    ) -> None:
        if optimize_memory_usage:
            raise ValueError("EpisodeReplayBuffer does not support optimize_memory_usage=True.")
        self.n_agents, _, self.n_actions = check_joint_spaces(
            observation_space, action_space, learner="EpisodeReplayBuffer"
        )
        super().__init__(buffer_size, observation_space, action_space, device, n_envs=n_envs)
        self.action_dtype = np.min_scalar_type(self.n_actions - 1)
        self.episodes: deque[Episode] = deque(maxlen=buffer_size)
        self.n_episodes_added = 0
        self._open: list[dict[str, list]] = [self._empty_record() for _ in range(n_envs)]

    @staticmethod
    def _empty_record() -> dict[str, list]:
        return {key: [] for key in (*JOINT_KEYS, "actions", "rewards")}

    def size(self) -> int:
        """:return: the number of stored (finished) episodes"""
        return len(self.episodes)

    @property
    def n_transitions(self) -> int:
        """:return: the number of stored transitions (sum of episode lengths)"""
        return sum(episode.length for episode in self.episodes)

    @property
    def nbytes(self) -> int:
        """:return: bytes held by the stored episodes' arrays"""
        return sum(episode.nbytes for episode in self.episodes)

    def reset(self) -> None:
        """Forget every stored and every unfinished episode."""
        super().reset()
        self.episodes.clear()
        self.discard_unfinished_episodes()

    def discard_unfinished_episodes(self) -> None:
        """Drop the episodes in progress (call it when the env is reset outside of an episode end)."""
        self._open = [self._empty_record() for _ in range(self.n_envs)]

    def _check_masks(self, action_mask: np.ndarray) -> None:
        empty = ~np.asarray(action_mask, dtype=bool).any(axis=-1)
        if empty.any():
            slot, agent = np.argwhere(empty)[0]
            raise ValueError(
                f"Agent {agent} of env slot {slot} has no available action in 'action_mask'; "
                "a dead agent must still be allowed its no-op action."
            )

    def add(  # type: ignore[override]
        self,
        obs: dict[str, np.ndarray],
        next_obs: dict[str, np.ndarray],
        action: np.ndarray,
        reward: np.ndarray,
        done: np.ndarray,
        infos: list[dict[str, Any]],
    ) -> None:
        """Append one joint transition per env slot; close the episodes of the slots that are done.

        :param obs: joint observations before the action, each key batched over env slots
        :param next_obs: observations after the action (the terminal observation where done)
        :param action: ``(n_envs, N)`` joint actions
        :param reward: ``(n_envs,)`` team rewards
        :param done: ``(n_envs,)`` episode ends (termination or truncation)
        :param infos: per-slot infos; ``TimeLimit.truncated`` marks a truncation
        """
        check_finite_batch({key: obs[key] for key in JOINT_KEYS}, "observation")
        self._check_masks(obs["action_mask"])
        reward = np.asarray(reward, dtype=np.float32).reshape(self.n_envs)
        check_finite_batch({"reward": reward}, "env output")
        action = np.asarray(action).reshape(self.n_envs, self.n_agents)
        done_slots = np.flatnonzero(done)
        if len(done_slots):
            check_finite_batch(
                {key: next_obs[key][done_slots] for key in JOINT_KEYS}, "terminal observation", done_slots
            )
        for slot in range(self.n_envs):
            record = self._open[slot]
            for key in JOINT_KEYS:
                record[key].append(np.array(obs[key][slot]))
            record["actions"].append(action[slot].astype(self.action_dtype))
            record["rewards"].append(reward[slot])
            if done[slot]:
                truncated = bool(infos[slot].get("TimeLimit.truncated", False))
                self._close_episode(slot, {key: next_obs[key][slot] for key in JOINT_KEYS}, not truncated)

    def _close_episode(self, slot: int, last_obs: dict[str, np.ndarray], terminated: bool) -> None:
        record = self._open[slot]
        for key in JOINT_KEYS:
            record[key].append(np.array(last_obs[key]))
        obs = np.stack(record["obs"]).astype(np.float32, copy=False)
        obs_present = obs.any(axis=-1)
        self.episodes.append(
            Episode(
                obs_rows=obs[obs_present],
                obs_present=obs_present,
                state=np.stack(record["state"]).astype(np.float32, copy=False),
                action_mask=np.stack(record["action_mask"]).astype(bool, copy=False),
                alive=np.stack(record["alive"]).astype(bool, copy=False),
                actions=np.stack(record["actions"]),
                rewards=np.asarray(record["rewards"], dtype=np.float32),
                terminated=terminated,
            )
        )
        self.n_episodes_added += 1
        self._open[slot] = self._empty_record()

    def sample(  # type: ignore[override]
        self, batch_size: int, env: VecNormalize | None = None
    ) -> EpisodeBatch:
        """Draw ``batch_size`` distinct episodes uniformly and pad them to the longest, longest first.

        :param batch_size: number of episodes (at most the number stored)
        :param env: unused (observations are stored unnormalised)
        :return: the padded batch on ``self.device``
        """
        if batch_size > len(self.episodes):
            raise ValueError(
                f"Cannot sample {batch_size} episodes: the replay buffer holds only {len(self.episodes)} "
                "finished episodes."
            )
        indices = np.random.choice(len(self.episodes), size=batch_size, replace=False)
        lengths = np.array([self.episodes[i].length for i in indices])
        return self._get_samples(indices[np.argsort(-lengths, kind="stable")])

    def _get_samples(  # type: ignore[override]
        self, batch_inds: np.ndarray, env: VecNormalize | None = None
    ) -> EpisodeBatch:
        episodes = [self.episodes[i] for i in batch_inds]
        batch, horizon = len(episodes), max(episode.length for episode in episodes)
        first = episodes[0]
        obs = np.zeros((batch, horizon + 1, *first.obs.shape[1:]), dtype=np.float32)
        state = np.zeros((batch, horizon + 1, *first.state.shape[1:]), dtype=np.float32)
        action_mask = np.ones((batch, horizon + 1, *first.action_mask.shape[1:]), dtype=bool)
        alive = np.zeros((batch, horizon + 1, self.n_agents), dtype=bool)
        actions = np.zeros((batch, horizon, self.n_agents), dtype=np.int64)
        rewards = np.zeros((batch, horizon), dtype=np.float32)
        terminated = np.zeros((batch, horizon), dtype=np.float32)
        filled = np.zeros((batch, horizon), dtype=np.float32)
        for row, episode in enumerate(episodes):
            length = episode.length
            obs[row, : length + 1][episode.obs_present] = episode.obs_rows
            state[row, : length + 1] = episode.state
            action_mask[row, : length + 1] = episode.action_mask
            alive[row, : length + 1] = episode.alive
            actions[row, :length] = episode.actions
            rewards[row, :length] = episode.rewards
            terminated[row, length - 1] = float(episode.terminated)
            filled[row, :length] = 1.0
        return EpisodeBatch(
            obs=self.to_torch(obs, copy=False),
            state=self.to_torch(state, copy=False),
            action_mask=self.to_torch(action_mask, copy=False),
            alive=self.to_torch(alive),
            actions=self.to_torch(actions),
            rewards=self.to_torch(rewards),
            terminated=self.to_torch(terminated),
            filled=self.to_torch(filled),
        )
