"""DGN: graph convolutional Q-learning for teams (Jiang et al., "Graph Convolutional Reinforcement
Learning", ICLR 2020), on the joint layout (``make_joint_vec_env``: one VecEnv slot per team).

One training step (:meth:`DGN.train`), on a minibatch of team transitions from the joint replay:

1. the neighbourhoods ``C`` (each agent's ``k`` nearest live agents, itself included) of step ``t``;
2. online ``Q(O_i, C)`` of every agent and the attention ``G_t`` of its second relation kernel;
3. the target network on the next observations **with the same** ``C`` (the paper keeps the graph
   unchanged over the two steps of a transition; agents that left the episode are dropped from it), giving
   ``y_i = r_i + gamma (1 - d_i) max_{a' available} Q'(O'_i, C)`` and the next attention ``G'_{t+1}``;
   ``d_i`` is the episode's termination, or 1 for an agent that left the episode at ``t + 1``;
4. the loss ``mean_i (Q(O_i, C)_{a_i} - y_i)^2 + lambda mean_{i, m} KL(G^m_t[i] || G'^m_{t+1}[i])``, both
   means over the agents alive at ``t`` (for the KL, also alive at ``t + 1`` with all their neighbours);
5. Polyak update of the target network.

Rewards are per agent: ``info["agent_rewards"]`` where the env reports them (the MPE tasks do), else the
team reward for every agent (the joint replay's rule). Acting is epsilon-greedy per agent over the
available actions; dead agents can only take their one available action and are left out of the loss.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
import torch as th
from graphmarl_envs.checks import check_float
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, Schedule
from stable_baselines3.common.utils import LinearSchedule

from sb3_graphmarl.common.joint_layout import random_available_actions
from sb3_graphmarl.dgn.policies import DGNPolicy, masked_q_max
from sb3_graphmarl.mahgac.buffers import JointReplayBuffer, JointReplayBufferSamples
from sb3_graphmarl.mahgac.joint_learners import JointTransitionAlgorithm
from sb3_graphmarl.nn.dgn import relation_kl


def q_learning_targets(
    rewards: th.Tensor, agent_dones: th.Tensor, next_values: th.Tensor, gamma: float
) -> th.Tensor:
    """``y_i = r_i + gamma (1 - d_i) V'_i``; all arguments ``(B, N)``."""
    return rewards + gamma * (1.0 - agent_dones) * next_values


def next_step_adjacency(adjacency: th.Tensor, next_alive: th.Tensor) -> th.Tensor:
    """Step ``t``'s neighbourhoods for step ``t + 1``, without the agents that left the episode (each agent
    keeps itself).

    :param adjacency: ``(B, N, N)`` bool neighbourhoods of step ``t``
    :param next_alive: ``(B, N)`` bool
    """
    is_self = th.eye(adjacency.shape[-1], dtype=th.bool, device=adjacency.device)
    return (adjacency & next_alive.unsqueeze(1)) | is_self


def masked_mean(values: th.Tensor, weights: th.Tensor) -> th.Tensor:
    """Mean of ``values`` over the entries where ``weights`` (0/1) is 1 (0 without any)."""
    return (values * weights).sum() / weights.sum().clamp(min=1.0)


class DGN(JointTransitionAlgorithm):
    """Graph convolutional reinforcement learning (see the module docstring).

    Defaults: the DGN paper's appendix table as cited in the README (Adam ``1e-4``, ``gamma = 0.96``, soft
    target updates with ``beta = 0.01``, epsilon from 0.6, relation regularisation ``lambda = 0.03``), batch
    128 and a 200k replay as in the authors' released Keras code (PKU-RL/DGN, Battle; the README lists
    where that script differs), and SB3's DQN where neither says (``learning_starts``, the annealed
    fraction, ``max_grad_norm = 10``); the networks' in :class:`~sb3_graphmarl.dgn.policies.DGNPolicy`.

    :param policy: ``"DGNPolicy"`` or a :class:`~sb3_graphmarl.dgn.policies.DGNPolicy` subclass
    :param env: a joint-layout VecEnv (``make_joint_vec_env``) or its id
    :param learning_rate: learning rate (float or schedule)
    :param buffer_size: replay capacity in team transitions
    :param learning_starts: team steps of uniformly random available actions before learning
    :param batch_size: minibatch size in team transitions
    :param tau: Polyak coefficient of the target network (1: hard copies every ``target_update_interval``)
    :param gamma: discount
    :param train_freq: update every ``train_freq`` VecEnv steps (or ``(n, "episode")``)
    :param gradient_steps: gradient steps per update (-1: as many as VecEnv steps collected)
    :param target_update_interval: gradient steps between target updates
    :param exploration_fraction: fraction of the training over which epsilon is annealed
    :param exploration_initial_eps: initial epsilon
    :param exploration_final_eps: final epsilon
    :param relation_coef: ``lambda``, weight of the temporal relation regulariser (0 disables it)
    :param max_grad_norm: gradient-norm clip
    :param replay_buffer_kwargs: kwargs of :class:`~sb3_graphmarl.mahgac.buffers.JointReplayBuffer`
    :param policy_kwargs: kwargs of the policy
    :param stats_window_size: episodes averaged in the rollout logs
    :param tensorboard_log: tensorboard log folder
    :param verbose: 0 silent, 1 info, 2 debug
    :param seed: random seed
    :param device: torch device
    :param _init_setup_model: build the networks at construction
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"DGNPolicy": DGNPolicy}
    learner: ClassVar[str] = "DGN"
    sized_by_agent_count: ClassVar[str] = "its neighbourhoods are sized by the agent count"
    policy: DGNPolicy
    replay_buffer: JointReplayBuffer  # type: ignore[assignment]

    def __init__(
        self,
        policy: str | type[DGNPolicy],
        env: GymEnv | str | None,
        learning_rate: float | Schedule = 1e-4,
        buffer_size: int = 200_000,
        learning_starts: int = 1000,
        batch_size: int = 128,
        tau: float = 0.01,
        gamma: float = 0.96,
        train_freq: int | tuple[int, str] = 1,
        gradient_steps: int = 1,
        target_update_interval: int = 1,
        exploration_fraction: float = 0.5,
        exploration_initial_eps: float = 0.6,
        exploration_final_eps: float = 0.05,
        relation_coef: float = 0.03,
        max_grad_norm: float = 10.0,
        replay_buffer_kwargs: dict[str, Any] | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        _init_setup_model: bool = True,
    ) -> None:
        check_float("exploration_fraction", exploration_fraction, 0.0, 1.0)
        check_float("exploration_initial_eps", exploration_initial_eps, 0.0, 1.0)
        check_float("exploration_final_eps", exploration_final_eps, 0.0, 1.0)
        check_float("relation_coef", relation_coef, 0.0)
        check_float("max_grad_norm", max_grad_norm, 0.0, low_open=True)
        if isinstance(target_update_interval, bool) or not isinstance(target_update_interval, int) or target_update_interval < 1:
            raise ValueError(f"target_update_interval must be an integer >= 1, got {target_update_interval!r}")
        super().__init__(
            policy, env, learning_rate, buffer_size=buffer_size, learning_starts=learning_starts,
            batch_size=batch_size, tau=tau, gamma=gamma, train_freq=train_freq, gradient_steps=gradient_steps,
            replay_buffer_class=JointReplayBuffer, replay_buffer_kwargs=replay_buffer_kwargs,
            policy_kwargs=policy_kwargs, stats_window_size=stats_window_size, tensorboard_log=tensorboard_log,
            verbose=verbose, seed=seed, device=device,
        )
        self.target_update_interval = target_update_interval
        self.exploration_fraction = exploration_fraction
        self.exploration_initial_eps = exploration_initial_eps
        self.exploration_final_eps = exploration_final_eps
        self.exploration_rate = exploration_initial_eps
        self.relation_coef = relation_coef
        self.max_grad_norm = max_grad_norm
        if _init_setup_model:
            self._setup_model()

    # ----------------------------------------------------------------------------------- setup
    def _setup_model(self) -> None:
        super()._setup_model()
        self.q_net = self.policy.q_net
        self.q_net_target = self.policy.q_net_target
        self.exploration_schedule = LinearSchedule(
            self.exploration_initial_eps, self.exploration_final_eps, self.exploration_fraction
        )

    # -------------------------------------------------------------------------------- acting
    def explore(self, actions: np.ndarray, action_mask: np.ndarray, exploration_rate: float) -> np.ndarray:
        """Replace each agent's action, with probability ``exploration_rate``, by a uniform available one.

        :param actions: ``(..., N)`` greedy actions
        :param action_mask: ``(..., N, A)`` bool
        :param exploration_rate: epsilon
        """
        if exploration_rate <= 0.0:
            return actions
        random_actions = random_available_actions(action_mask)
        explore = np.random.random_sample(actions.shape) < exploration_rate
        return np.where(explore, random_actions, actions)

    def predict(  # type: ignore[override]
        self,
        observation: dict[str, np.ndarray],
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        """Joint actions: greedy among the available ones with ``deterministic``, else epsilon-greedy.

        :return: ``(n_envs, N)`` actions (``(N,)`` for one env) and None
        """
        actions, state = self.policy.predict(observation, state, episode_start, deterministic=True)
        if not deterministic:
            mask = np.asarray(observation["action_mask"]).astype(bool)
            actions = self.explore(actions, mask, self.exploration_rate)
        return actions, state

    def _sample_action(
        self, learning_starts: int, action_noise: Any = None, n_envs: int = 1
    ) -> tuple[np.ndarray, np.ndarray]:
        """Before ``learning_starts``, uniformly random available actions; then epsilon-greedy."""
        if self.num_timesteps < learning_starts:
            actions = random_available_actions(np.asarray(self._last_obs["action_mask"]).astype(bool))  # type: ignore[index]
        else:
            actions, _ = self.predict(self._last_obs, deterministic=False)  # type: ignore[arg-type]
        return actions, actions

    def _on_step(self) -> None:
        self.exploration_rate = self.exploration_schedule(self._current_progress_remaining)
        self.logger.record("rollout/exploration_rate", self.exploration_rate)

    # ------------------------------------------------------------------------------ training
    def compute_loss(self, data: JointReplayBufferSamples) -> tuple[th.Tensor, dict[str, float]]:
        """The loss of a minibatch (Q-learning plus the weighted relation regulariser) and its diagnostics.

        :param data: the minibatch
        """
        obs = self.policy.prepare_observations(data.observations)
        next_obs = self.policy.prepare_observations(data.next_observations)
        alive = obs["alive"].float()
        adjacency = self.policy.neighbourhood(obs)
        q_values, attention = self.q_net(obs["obs"], adjacency)
        with th.no_grad():
            next_adjacency = next_step_adjacency(adjacency, next_obs["alive"])
            next_q_values, next_attention = self.q_net_target(next_obs["obs"], next_adjacency)
            next_values = masked_q_max(next_q_values, next_obs["action_mask"])[0]
            agent_dones = th.maximum(data.dones, (~next_obs["alive"]).float())
            targets = q_learning_targets(data.rewards, agent_dones, next_values, self.gamma)
        q_taken = q_values.gather(-1, data.actions.unsqueeze(-1)).squeeze(-1)
        td_loss = masked_mean((q_taken - targets) ** 2, alive)
        # The KL compares two distributions over one neighbourhood: agents that left at t + 1, or whose
        # neighbourhood lost a member that did, are left out.
        unchanged = (next_adjacency == adjacency).all(dim=-1) & next_obs["alive"]
        kl = relation_kl(attention, next_attention).mean(dim=1)  # (B, N), mean over the heads
        relation_loss = masked_mean(kl, alive * unchanged.float())
        loss = td_loss + self.relation_coef * relation_loss
        diagnostics = {
            "td_loss": td_loss.item(),
            "relation_loss": relation_loss.item(),
            "q_taken_mean": masked_mean(q_taken.detach(), alive).item(),
        }
        return loss, diagnostics

    def train(self, gradient_steps: int, batch_size: int = 128) -> None:
        """Make ``gradient_steps`` updates on ``batch_size`` team transitions each.

        :raises FloatingPointError: when the loss or the gradient norm is not finite (the update is not applied)
        """
        self.policy.set_training_mode(True)
        self._update_learning_rate(self.policy.optimizer)
        logs: dict[str, list[float]] = {}
        for _ in range(gradient_steps):
            data = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)
            loss, diagnostics = self.compute_loss(data)
            self._check_finite("loss", loss)
            self.policy.optimizer.zero_grad()
            loss.backward()
            grad_norm = th.nn.utils.clip_grad_norm_(self.q_net.parameters(), self.max_grad_norm)
            diagnostics["grad_norm"] = self._check_finite("gradient norm", grad_norm)
            self.policy.optimizer.step()
            self._n_updates += 1
            if self._n_updates % self.target_update_interval == 0:
                self.policy.soft_update_target(self.tau)
            for key, value in diagnostics.items():
                logs.setdefault(key, []).append(value)
        self._record_train_logs(logs)

    def _optimizers(self) -> list[th.optim.Optimizer]:
        return [self.policy.optimizer]

    # ------------------------------------------------------------------------------ saving
    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "q_net", "q_net_target"]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        return ["policy", "policy.optimizer"], []
