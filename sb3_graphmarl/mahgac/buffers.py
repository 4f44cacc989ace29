"""Joint replay for centralised critics: one entry per team and time step.

A centralised critic ``Q_i(o, a)`` needs every agent's observation and action of the same step, so an
entry holds the whole team: the joint observation ``Dict`` (agent axis inside each array), the joint
action ``(N,)``, one reward per agent ``(N,)``, the next joint observation and the done flag. This is
the joint layout of ``make_joint_vec_env`` stored as it comes; sampling draws whole teams.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import BaseBuffer
from stable_baselines3.common.vec_env import VecNormalize

from sb3_graphmarl.common.finite import check_finite_batch


class JointReplayBufferSamples(NamedTuple):
    """A minibatch of team transitions.

    :param observations: joint observations, each ``(B, N, ...)``
    :param actions: ``(B, N)`` long joint actions
    :param next_observations: joint next observations
    :param dones: ``(B, 1)`` float, 1 where the episode terminated (time-limit truncations are 0)
    :param rewards: ``(B, N)`` float per-agent rewards
    """

    observations: dict[str, th.Tensor]
    actions: th.Tensor
    next_observations: dict[str, th.Tensor]
    dones: th.Tensor
    rewards: th.Tensor


def compact_dtype(space: spaces.Box) -> np.dtype:
    """The smallest dtype that holds the values of ``space`` exactly (masks and group ids fit in int8).

    :param space: a ``Box``
    :return: int8 for integer boxes with bounds in ``[-128, 127]``, else the space's dtype
    """
    if np.issubdtype(space.dtype, np.integer) and space.low.min() >= -128 and space.high.max() <= 127:
        return np.dtype(np.int8)
    return space.dtype


def map_store(store: np.ndarray | dict[str, np.ndarray], fn: Callable[[np.ndarray], np.ndarray]) -> Any:
    """``fn`` applied to a store of the buffer: an array, or each array of a dict of them (observations)."""
    return {key: fn(value) for key, value in store.items()} if isinstance(store, dict) else fn(store)


class JointReplayBuffer(BaseBuffer):
    """Replay buffer of team transitions for centralised multi-agent critics.

    Rewards per agent are read from ``info["agent_rewards"]`` when the env reports them (a length-``N``
    sequence) and are otherwise the team reward given to every agent.

    :param buffer_size: capacity in team transitions (split across the envs)
    :param observation_space: the joint observation ``Dict`` space
    :param action_space: ``MultiDiscrete([A] * N)``
    :param device: where sampled tensors go
    :param n_envs: parallel teams
    :param optimize_memory_usage: not supported (``Dict`` observations); must be False
    :param handle_timeout_termination: treat ``info["TimeLimit.truncated"]`` as not done, so the
        target bootstraps
    :param observation_keys: the keys to store (default: all); keys the networks never read need no memory
    :param reward_scaling: divide sampled rewards by the standard deviation of the stored ones (per
        agent), as MAAC normalises them
    :param reward_centering: with ``reward_scaling``, first subtract the stored rewards' mean (per agent),
        as MAAC also does. A shift alone would change the task where episodes end (a negative reward per
        step rewards finishing early; centred, a step may earn more than the end of the episode), so a
        terminal transition also gets the value of what follows an end, zero rewards centred:
        ``discount * (-mean / std) / (1 - discount)``. Every return then moves by the same constant
        ``-mean / (std (1 - discount))`` and the centred task has the optimal policies of the uncentred one
        (MAAC's tasks have fixed-length episodes, where the two agree without it).
    :param discount: the learner's discount ``gamma``, needed by ``reward_centering`` (above)
    """

    observation_space: spaces.Dict
    action_space: spaces.MultiDiscrete

    def __init__(
        self,
        buffer_size: int,
        observation_space: spaces.Dict,
        action_space: spaces.MultiDiscrete,
        device: th.device | str = "auto",
        n_envs: int = 1,
        optimize_memory_usage: bool = False,
        handle_timeout_termination: bool = True,
        observation_keys: Sequence[str] | None = None,
        reward_scaling: bool = False,
        reward_centering: bool = False,
        discount: float | None = None,
    ) -> None:
        if not isinstance(observation_space, spaces.Dict):
            raise TypeError(
                f"JointReplayBuffer needs the joint layout's Dict observation space, got {observation_space}"
            )
        if not isinstance(action_space, spaces.MultiDiscrete):
            raise TypeError(f"JointReplayBuffer needs a MultiDiscrete joint action space, got {action_space}")
        if optimize_memory_usage:
            raise ValueError(
                "optimize_memory_usage is not supported by JointReplayBuffer (Dict observations)"
            )
        super().__init__(buffer_size, observation_space, action_space, device, n_envs=n_envs)
        self.buffer_size = max(buffer_size // n_envs, 1)
        keys = list(observation_space.spaces) if observation_keys is None else list(observation_keys)
        unknown = [key for key in keys if key not in observation_space.spaces]
        if unknown:
            raise KeyError(
                f"observation_keys {unknown} are not in the observation space (keys: {list(observation_space.spaces)})"
            )
        self.observation_keys = keys
        self.n_agents = int(action_space.nvec.shape[0])
        self.handle_timeout_termination = handle_timeout_termination
        if reward_centering and not reward_scaling:
            raise ValueError("reward_centering=True needs reward_scaling=True (MAAC's normalisation does both)")
        if reward_centering and (discount is None or not 0 <= discount < 1):
            raise ValueError(
                f"reward_centering=True needs the learner's discount in [0, 1) (discount=gamma), got {discount!r}: "
                "the end of an episode is worth -mean / (std (1 - discount)) in centred rewards"
            )
        self.reward_scaling = reward_scaling
        self.reward_centering = reward_centering
        self.discount = discount

        dtypes = {key: compact_dtype(observation_space[key]) for key in keys}  # type: ignore[arg-type]
        shape = (self.buffer_size, self.n_envs)
        self._check_memory(keys, dtypes)
        # np.zeros (not zeros_like) leaves untouched pages unallocated until they are written.
        self.observations = {
            key: np.zeros(shape + observation_space[key].shape, dtype=dtypes[key]) for key in keys
        }
        self.next_observations = {
            key: np.zeros(shape + observation_space[key].shape, dtype=dtypes[key]) for key in keys
        }
        self.actions = np.zeros(
            shape + (self.n_agents,), dtype=np.int64 if action_space.nvec.max() > 127 else np.int8
        )
        self.rewards = np.zeros(shape + (self.n_agents,), dtype=np.float32)
        self.dones = np.zeros(shape, dtype=np.float32)
        self.timeouts = np.zeros(shape, dtype=np.float32)
        # Running moments of the stored rewards, per agent, updated as entries are written and overwritten.
        self._reward_sum = np.zeros(self.n_agents)
        self._reward_square_sum = np.zeros(self.n_agents)

    def _check_memory(self, keys: list[str], dtypes: dict[str, np.dtype]) -> None:
        """Warn before allocating more memory than the machine has (where that can be known)."""
        try:
            available = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
        except (AttributeError, ValueError, OSError):
            return
        per_entry = 2 * sum(
            int(np.prod(self.observation_space[key].shape)) * dtypes[key].itemsize for key in keys
        )
        total = per_entry * self.buffer_size * self.n_envs
        if total > available:
            warnings.warn(
                f"the replay buffer needs {total / 1e9:.1f} GB but only {available / 1e9:.1f} GB are available; "
                "lower buffer_size or store fewer observation_keys",
                UserWarning,
                stacklevel=3,
            )

    def add(
        self,
        obs: dict[str, np.ndarray],
        next_obs: dict[str, np.ndarray],
        action: np.ndarray,
        reward: np.ndarray,
        done: np.ndarray,
        infos: list[dict[str, Any]],
    ) -> None:
        """Store one step of every team (the signature of SB3's buffers, so ``OffPolicyAlgorithm`` feeds it).

        :param obs: joint observations ``(n_envs, N, ...)`` per key
        :param next_obs: next joint observations (the terminal ones where an episode ended)
        :param action: ``(n_envs, N)`` joint actions
        :param reward: ``(n_envs,)`` team rewards
        :param done: ``(n_envs,)`` episode ends
        :param infos: per-team infos (``agent_rewards``, ``TimeLimit.truncated``)
        """
        check_finite_batch({key: obs[key] for key in self.observation_keys}, "observation")
        check_finite_batch({key: next_obs[key] for key in self.observation_keys}, "next observation")
        for key in self.observation_keys:
            self.observations[key][self.pos] = np.asarray(obs[key])
            self.next_observations[key][self.pos] = np.asarray(next_obs[key])
        self.actions[self.pos] = np.asarray(action).reshape(self.n_envs, self.n_agents)
        agent_rewards = np.empty((self.n_envs, self.n_agents), dtype=np.float32)
        for env, info in enumerate(infos):
            rewards = info.get("agent_rewards")
            agent_rewards[env] = (
                reward[env]
                if rewards is None
                else np.asarray(rewards, dtype=np.float32).reshape(self.n_agents)
            )
        check_finite_batch({"reward": agent_rewards}, "env output")
        if self.full:
            old = self.rewards[self.pos].astype(np.float64)
            self._reward_sum -= old.sum(axis=0)
            self._reward_square_sum -= (old**2).sum(axis=0)
        self.rewards[self.pos] = agent_rewards
        self._reward_sum += agent_rewards.sum(axis=0)
        self._reward_square_sum += (agent_rewards.astype(np.float64) ** 2).sum(axis=0)
        self.dones[self.pos] = np.asarray(done, dtype=np.float32)
        if self.handle_timeout_termination:
            self.timeouts[self.pos] = np.array(
                [info.get("TimeLimit.truncated", False) for info in infos], dtype=np.float32
            )
        self.pos += 1
        if self.pos == self.buffer_size:
            self.full = True
            self.pos = 0

    # One row per buffer position in each of these (the observation stores are dicts of such arrays).
    _ROW_STORES = ("observations", "next_observations", "actions", "rewards", "dones", "timeouts")

    def __getstate__(self) -> dict[str, Any]:
        """Pickle (``save_replay_buffer``, checkpoints) only the rows written so far: a buffer saved early in
        a run costs what it holds, not its capacity (200k entries of 10-agent teams are 3.2 GB)."""
        state = self.__dict__.copy()
        if not self.full:
            rows = self.pos
            for name in self._ROW_STORES:
                state[name] = map_store(state[name], lambda stored: stored[:rows])
            state["_stored_rows"] = rows
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        """Restore a pickle of :meth:`__getstate__`, giving the stores back their full capacity (unwritten
        rows are zeros, as after ``__init__``). Pickles of whole stores load as they are."""
        rows = state.pop("_stored_rows", None)
        state.setdefault("discount", None)  # pickled before centring took the discount
        self.__dict__.update(state)
        if rows is None:
            return

        def regrow(stored: np.ndarray) -> np.ndarray:
            store = np.zeros((self.buffer_size, *stored.shape[1:]), dtype=stored.dtype)
            store[:rows] = stored
            return store

        for name in self._ROW_STORES:
            setattr(self, name, map_store(getattr(self, name), regrow))

    def reward_mean(self) -> np.ndarray:
        """:return: ``(N,)`` mean of the stored rewards per agent"""
        count = self.size() * self.n_envs
        return self._reward_sum / count if count else np.zeros(self.n_agents)

    def reward_std(self) -> np.ndarray:
        """:return: ``(N,)`` standard deviation of the stored rewards per agent"""
        count = self.size() * self.n_envs
        if count == 0:
            return np.ones(self.n_agents)
        return np.sqrt(np.maximum(self._reward_square_sum / count - self.reward_mean() ** 2, 0.0))

    def sample(self, batch_size: int, env: VecNormalize | None = None) -> JointReplayBufferSamples:  # type: ignore[override]
        """Draw ``batch_size`` team transitions uniformly.

        :param batch_size: minibatch size
        :param env: a ``VecNormalize`` whose statistics normalise the observations and rewards
        :return: the minibatch
        """
        if self.size() == 0:
            raise RuntimeError("cannot sample from an empty replay buffer")
        batch_inds = np.random.randint(0, self.size(), size=batch_size)
        return self._get_samples(batch_inds, env=env)

    def _get_samples(
        self, batch_inds: np.ndarray, env: VecNormalize | None = None
    ) -> JointReplayBufferSamples:  # type: ignore[override]
        env_inds = np.random.randint(0, high=self.n_envs, size=(len(batch_inds),))

        def observations(store: dict[str, np.ndarray]) -> dict[str, th.Tensor]:
            selected = {key: value[batch_inds, env_inds] for key, value in store.items()}
            selected = self._normalize_obs(selected, env)  # type: ignore[assignment]
            return {key: self.to_torch(value) for key, value in selected.items()}

        rewards = self._normalize_reward(self.rewards[batch_inds, env_inds], env)
        dones = self.dones[batch_inds, env_inds] * (1 - self.timeouts[batch_inds, env_inds])
        if self.reward_scaling:
            std = np.maximum(self.reward_std(), 1e-8)
            if self.reward_centering:
                shift = self.reward_mean() / std
                rewards = rewards / std - shift + dones[:, None] * self.discount * -shift / (1 - self.discount)
            else:
                rewards = rewards / std
        return JointReplayBufferSamples(
            observations=observations(self.observations),
            actions=self.to_torch(self.actions[batch_inds, env_inds].astype(np.int64)),
            next_observations=observations(self.next_observations),
            dones=self.to_torch(dones.reshape(-1, 1).astype(np.float32)),
            rewards=self.to_torch(rewards.astype(np.float32)),
        )
