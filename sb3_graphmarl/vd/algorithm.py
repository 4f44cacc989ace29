"""Value decomposition with recurrent agents and coordination graphs (QMIX, DICG, GACG, G2ACG).

One training step, top to bottom (:meth:`ValueDecomposition.train`):

1. sample B whole episodes from the episode replay, padded to the longest (``filled`` masks the rest);
2. unroll the online agents over every valid step from a zero GRU state; gather the chosen actions' Q-values
   and mix them with the state into ``Q_tot(s_t, a_t)`` (on the existing transitions only);
3. unroll the target agents (their coordination module takes what the online one computed from the batch
   alone, e.g. a frozen divider's groups); pick the next actions (double-Q: the online argmax among the
   available actions, otherwise the target's masked max) and mix them with the target mixer;
4. build 1-step or TD(lambda) targets (a termination does not bootstrap; a time-limit truncation does
   only with ``time_limit_bootstrap=True``);
5. minimise the masked mean squared TD error plus the coordination module's auxiliary loss, with
   gradient-norm clipping; update the targets (hard copy every K episodes, or soft with tau < 1).
"""

from __future__ import annotations

from collections import deque
from typing import Any, ClassVar, TypeVar

import numpy as np
import torch as th
from torch import nn
from graphmarl_envs.checks import check_float
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule
from stable_baselines3.common.utils import LinearSchedule, configure_logger

from sb3_graphmarl.common.joint_layout import random_available_actions
from sb3_graphmarl.common.joint_off_policy import JointOffPolicyAlgorithm
from sb3_graphmarl.vd.buffers import EpisodeBatch, EpisodeReplayBuffer
from sb3_graphmarl.vd.policies import GraphPolicy, GraphPolicyState, masked_argmax

SelfValueDecomposition = TypeVar("SelfValueDecomposition", bound="ValueDecomposition")


def one_step_targets(
    rewards: th.Tensor, terminated: th.Tensor, next_values: th.Tensor, gamma: float
) -> th.Tensor:
    """``y_t = r_t + gamma (1 - terminated_t) Q_tot'(s_{t+1})``; all arguments ``(B, T)``."""
    return rewards + gamma * (1.0 - terminated) * next_values


def episode_ends(filled: th.Tensor) -> th.Tensor:
    """``(B, T)`` float, 1 at the last transition of each episode (terminated or truncated) of a batch
    whose ``filled`` mask is 1 on the transitions that exist."""
    following = th.cat([filled[:, 1:], th.zeros_like(filled[:, :1])], dim=1)
    return filled * (1.0 - following)


def mix_transitions(
    mixer: nn.Module, agent_values: th.Tensor, state: th.Tensor, filled: th.Tensor
) -> th.Tensor:
    """Team values ``(B, T)`` of the transitions that exist (``filled``), zero on the padding.

    A mixer is a function of one step, so only the existing transitions are mixed: in a batch of
    episodes of mixed lengths the padding is much of the batch.

    :param agent_values: ``(B, T, N)``
    :param state: ``(B, T, S)`` the state each value is mixed with
    :param filled: ``(B, T)`` 1 where the transition exists
    """
    steps = filled.bool()
    mixed = mixer(agent_values[steps], state[steps]).squeeze(-1)
    return agent_values.new_zeros(steps.shape).masked_scatter(steps, mixed)


def td_lambda_targets(
    rewards: th.Tensor,
    terminated: th.Tensor,
    filled: th.Tensor,
    next_values: th.Tensor,
    gamma: float,
    td_lambda: float,
) -> th.Tensor:
    """TD(lambda) returns ``G_t = r_t + gamma (1 - d_t) [(1 - lambda) Q'_{t+1} + lambda G_{t+1}]``.

    The recursion bootstraps with ``Q'_{t+1}`` at the last transition of each episode (so a truncated
    episode keeps its tail value); with ``td_lambda = 0`` it equals :func:`one_step_targets`.

    :param rewards: ``(B, T)``
    :param terminated: ``(B, T)`` 1 at a terminating transition
    :param filled: ``(B, T)`` 1 where the transition exists
    :param next_values: ``(B, T)`` target ``Q_tot`` of the state after each transition
    """
    returns = th.empty_like(rewards)
    following = next_values[:, -1]
    for t in reversed(range(rewards.shape[1])):
        has_next = filled[:, t + 1] if t + 1 < rewards.shape[1] else th.zeros_like(following)
        blended = (1.0 - td_lambda) * next_values[:, t] + td_lambda * following
        bootstrap = th.where(has_next.bool(), blended, next_values[:, t])
        returns[:, t] = rewards[:, t] + gamma * (1.0 - terminated[:, t]) * bootstrap
        following = returns[:, t]
    return returns


class ValueDecomposition(JointOffPolicyAlgorithm):
    """Value-decomposition Q-learning with recurrent agents, a graph-message module and a mixer.

    The defaults are the profile of the GACG repository / pymarl (see ``sb3_graphmarl.vd.presets``).
    Works on the joint multi-agent layout (``make_joint_vec_env``): several worlds feed one episode
    replay; one update is made per ``train_freq_episodes`` finished episodes.

    :param policy: ``"GraphPolicy"`` or a :class:`GraphPolicy` subclass
    :param env: a joint-layout VecEnv or gym env, or an id / env name passed to ``make_joint_vec_env``
    :param learning_rate: learning rate (float or schedule of the remaining progress)
    :param buffer_size: replay capacity in **episodes**
    :param learning_starts: env steps of uniformly random (masked) actions before learning starts;
        updates also wait until ``batch_size`` episodes are stored
    :param batch_size: episodes per update
    :param tau: soft target-update coefficient; 1 means hard copies every ``target_update_interval`` episodes
    :param gamma: discount factor
    :param train_freq_episodes: finished episodes (over all worlds) per update round; None means
        ``n_envs`` (one round per episode of each world, as pymarl's runners do)
    :param gradient_steps: gradient steps per update round
    :param target_update_interval: episodes between hard target updates (used when ``tau == 1``)
    :param exploration_initial_eps: initial epsilon
    :param exploration_final_eps: final epsilon
    :param exploration_anneal_steps: env steps of the linear epsilon anneal
    :param td_lambda: None for 1-step targets, else the TD(lambda) parameter
    :param double_q: pick the next actions with the online network
    :param time_limit_bootstrap: whether a time-limit truncation bootstraps from the value of the
        episode's last state. False (the default) ends it like a termination, as every reference does on
        SMAC: SMAC marks a time-out ``episode_limit`` only with ``continuing_episode=True``, which pymarl's,
        pymarl2's and the GACG code's SMAC configs leave off, so their learners store the time-out as
        terminal; EPyMARL does the same under gymnasium's ``TimeLimit``. True bootstraps it (the textbook
        treatment of a time limit that is not part of the task), which lets the values of a team that
        keeps out of the enemy's reach drift upward, since nothing in the state says the limit is near
    :param td_loss_coef: weight of the masked mean squared TD error: 1 in pymarl and the GACG code, 0.5 in
        pymarl2 (its ``0.5 * td_error ** 2``); with Adam it matters only through gradient clipping
    :param max_grad_norm: gradient-norm clipping threshold (None: no clipping)
    :param replay_buffer_kwargs: extra keyword arguments of :class:`EpisodeReplayBuffer`
    :param policy_kwargs: keyword arguments of the policy (``coordination``, ``coordination_kwargs``,
        ``mixer``, ``hidden_dim``, ``optimizer_class``, ...)
    :param stats_window_size: episodes averaged in the rollout logs
    :param tensorboard_log: tensorboard log folder (None: no tensorboard)
    :param verbose: 0 silent, 1 info, 2 debug
    :param seed: random seed
    :param device: torch device ("auto", "cpu", "cuda")
    :param _init_setup_model: build the networks at construction
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"GraphPolicy": GraphPolicy}
    learner: ClassVar[str] = "Value-decomposition algorithms"
    sized_by_agent_count: ClassVar[str] = "the agent network's one-hot ids and the mixer are sized by the agent count"
    replay_buffer_family: ClassVar[type[EpisodeReplayBuffer]] = EpisodeReplayBuffer
    #: coordination module used unless ``policy_kwargs["coordination"]`` says otherwise
    default_coordination: ClassVar[str] = "none"
    policy: GraphPolicy
    replay_buffer: EpisodeReplayBuffer  # type: ignore[assignment]

    def __init__(
        self,
        policy: str | type[GraphPolicy],
        env: GymEnv | str | None,
        learning_rate: float | Schedule = 5e-4,
        buffer_size: int = 5000,
        learning_starts: int = 0,
        batch_size: int = 32,
        tau: float = 1.0,
        gamma: float = 0.99,
        train_freq_episodes: int | None = None,
        gradient_steps: int = 1,
        target_update_interval: int = 200,
        exploration_initial_eps: float = 1.0,
        exploration_final_eps: float = 0.05,
        exploration_anneal_steps: int = 50_000,
        td_lambda: float | None = None,
        double_q: bool = True,
        time_limit_bootstrap: bool = False,
        td_loss_coef: float = 1.0,
        max_grad_norm: float | None = 10.0,
        replay_buffer_kwargs: dict[str, Any] | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        _init_setup_model: bool = True,
    ) -> None:
        check_float("exploration_initial_eps", exploration_initial_eps, 0.0, 1.0)
        check_float("exploration_final_eps", exploration_final_eps, 0.0, 1.0)
        if td_lambda is not None:
            check_float("td_lambda", td_lambda, 0.0, 1.0)
        check_float("td_loss_coef", td_loss_coef, 0.0, low_open=True)
        if train_freq_episodes is not None and train_freq_episodes < 1:
            raise ValueError(f"train_freq_episodes must be >= 1 or None, got {train_freq_episodes}")
        if gradient_steps < 0:
            raise ValueError(f"gradient_steps must be >= 0, got {gradient_steps}")
        policy_kwargs = dict(policy_kwargs or {})
        policy_kwargs.setdefault("coordination", self.default_coordination)
        super().__init__(
            policy, env, learning_rate, buffer_size=buffer_size, learning_starts=learning_starts,
            batch_size=batch_size, tau=tau, gamma=gamma, train_freq=(1, "step"), gradient_steps=gradient_steps,
            replay_buffer_class=EpisodeReplayBuffer, replay_buffer_kwargs=replay_buffer_kwargs,
            policy_kwargs=policy_kwargs, stats_window_size=stats_window_size, tensorboard_log=tensorboard_log,
            verbose=verbose, seed=seed, device=device,
        )
        self.train_freq_episodes = train_freq_episodes
        self.target_update_interval = target_update_interval
        self.exploration_initial_eps = exploration_initial_eps
        self.exploration_final_eps = exploration_final_eps
        self.exploration_anneal_steps = exploration_anneal_steps
        self.exploration_rate = exploration_initial_eps
        self.td_lambda = td_lambda
        self.double_q = double_q
        self.time_limit_bootstrap = time_limit_bootstrap
        self.td_loss_coef = td_loss_coef
        self.max_grad_norm = max_grad_norm
        self._last_target_update_episode = 0
        self._episodes_since_update = 0
        self._rollout_state: GraphPolicyState | None = None
        self._episode_returns: np.ndarray | None = None
        self._episode_lengths: np.ndarray | None = None
        self._win_buffer: deque[float] = deque(maxlen=stats_window_size)
        if _init_setup_model:
            self._setup_model()

    # ----------------------------------------------------------------------------------- setup
    def _setup_model(self) -> None:
        super()._setup_model()
        self._create_aliases()
        self.exploration_schedule = LinearSchedule(
            self.exploration_initial_eps, self.exploration_final_eps, 1.0
        )

    def _create_aliases(self) -> None:
        self.q_net = self.policy.q_net
        self.q_net_target = self.policy.q_net_target
        self.mixer = self.policy.mixer
        self.mixer_target = self.policy.mixer_target

    def _smallest_replay(self, batch_size: int, n_envs: int) -> tuple[int, str]:
        # Episodes are sampled without replacement: a replay smaller than a batch would never train.
        return batch_size, f"batch_size={batch_size} episodes"

    @classmethod
    def _holds_own_policy(cls, data: dict[str, Any]) -> bool:
        # QMIX, DICG, GACG and G2ACG share GraphPolicy: a file's coordination module tells them apart.
        coordination = (data.get("policy_kwargs") or {}).get("coordination")
        named_other = isinstance(coordination, str) and coordination != cls.default_coordination
        return super()._holds_own_policy(data) and not named_other

    def _adopt_replay_buffer(self, buffer: EpisodeReplayBuffer) -> EpisodeReplayBuffer:
        # Its unfinished episodes are dropped: the env restarts (and may have another number of worlds).
        buffer.n_envs = self.n_envs
        buffer.discard_unfinished_episodes()
        return buffer

    def _excluded_save_params(self) -> list[str]:
        # Aliases into the policy, and collection state tied to the env (rebuilt by the next learn()).
        return [
            *super()._excluded_save_params(),
            "q_net",
            "q_net_target",
            "mixer",
            "mixer_target",
            "_rollout_state",
            "_episode_returns",
            "_episode_lengths",
            "_last_obs",
            "_last_original_obs",
            "_last_episode_starts",
        ]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        return ["policy", "policy.optimizer"], []

    # -------------------------------------------------------------------------------- acting
    def _explore(self, actions: np.ndarray, action_mask: np.ndarray, exploration_rate: float) -> np.ndarray:
        """Replace each agent's action, with probability ``exploration_rate``, by a uniform available one."""
        if exploration_rate <= 0.0:
            return actions
        random_actions = random_available_actions(action_mask)
        explore = np.random.random_sample(actions.shape) < exploration_rate
        return np.where(explore, random_actions, actions)

    def predict(  # type: ignore[override]
        self,
        observation: dict[str, np.ndarray],
        state: GraphPolicyState | tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, GraphPolicyState]:
        """Joint actions (masked epsilon-greedy, or greedy if ``deterministic``) and the next recurrent state.

        :param observation: joint observation, batched over envs or for one env
        :param state: the state returned by the previous call (None: every episode starts now)
        :param episode_start: ``(n_envs,)`` True where a new episode starts
        :param deterministic: greedy actions (evaluation)
        :return: ``(n_envs, N)`` actions (``(N,)`` for one env) and the state to pass next time (numpy arrays)
        """
        exploration_rate = 0.0 if deterministic else self.exploration_rate
        actions, state = self.policy.predict(observation, state, episode_start, deterministic)
        actions = self._explore(actions, np.asarray(observation["action_mask"], dtype=bool), exploration_rate)
        # The next step's input is the action actually taken.
        last_action = actions if actions.ndim == 2 else actions[None]
        return actions, state._replace(last_action=np.asarray(last_action, dtype=np.int64))

    def _sample_action(
        self, learning_starts: int, action_noise: Any = None, n_envs: int = 1
    ) -> tuple[np.ndarray, np.ndarray]:
        """The epsilon-greedy joint actions of the collection step; the recurrent state stays on the device."""
        # The agents run even during warm-up so that their GRU state is right when learning starts.
        exploration_rate = 1.0 if self.num_timesteps < learning_starts else self.exploration_rate
        observation: dict[str, np.ndarray] = self._last_obs  # type: ignore[assignment]
        obs, alive, action_mask = self.policy.observation_tensors(observation)
        state = self.policy.start_episodes(self._rollout_state, self._last_episode_starts, len(obs))
        greedy, state = self.policy.greedy_step(obs, alive, action_mask, state)
        mask = np.asarray(observation["action_mask"], dtype=bool)
        actions = self._explore(greedy.cpu().numpy(), mask, exploration_rate)
        # The next step's input is the action actually taken.
        self._rollout_state = state._replace(last_action=th.as_tensor(actions, device=greedy.device))
        return actions, actions

    # ---------------------------------------------------------------------------- collection
    def _setup_learn(
        self,
        total_timesteps: int,
        callback: MaybeCallback = None,
        reset_num_timesteps: bool = True,
        tb_log_name: str = "run",
        progress_bar: bool = False,
    ) -> tuple[int, BaseCallback]:
        env_resets = reset_num_timesteps or self._last_obs is None
        result = super()._setup_learn(
            total_timesteps, callback, reset_num_timesteps, tb_log_name, progress_bar
        )
        if env_resets or self._rollout_state is None:
            self.replay_buffer.discard_unfinished_episodes()
            self._rollout_state = None
            self._episode_returns = np.zeros(self.n_envs)
            self._episode_lengths = np.zeros(self.n_envs, dtype=np.int64)
        return result

    def _store_transition(
        self,
        replay_buffer: ReplayBuffer,
        buffer_action: np.ndarray,
        new_obs: np.ndarray | dict[str, np.ndarray],
        reward: np.ndarray,
        dones: np.ndarray,
        infos: list[dict[str, Any]],
    ) -> None:
        self._record_episode_statistics(reward, dones, infos)
        super()._store_transition(replay_buffer, buffer_action, new_obs, reward, dones, infos)
        self._last_episode_starts = np.asarray(dones, dtype=bool)

    def _record_episode_statistics(
        self, reward: np.ndarray, dones: np.ndarray, infos: list[dict[str, Any]]
    ) -> None:
        """Team returns and win rates for the logger (also for envs without a Monitor wrapper)."""
        assert self._episode_returns is not None and self._episode_lengths is not None
        assert self.ep_info_buffer is not None
        self._episode_returns += reward
        self._episode_lengths += 1
        for slot in np.flatnonzero(dones):
            info = infos[slot]
            if "episode" not in info:
                self.ep_info_buffer.append(
                    {"r": float(self._episode_returns[slot]), "l": int(self._episode_lengths[slot]), "t": 0.0}
                )
            if "battle_won" in info:  # the success rate comes from the team info's is_success alias
                self._win_buffer.append(float(info["battle_won"]))
            self._episode_returns[slot] = 0.0
            self._episode_lengths[slot] = 0

    def _on_step(self) -> None:
        progress = min(1.0, self.num_timesteps / max(1, self.exploration_anneal_steps))
        self.exploration_rate = self.exploration_schedule(1.0 - progress)

    def dump_logs(self) -> None:
        self.logger.record("rollout/exploration_rate", self.exploration_rate)
        if self._win_buffer:
            self.logger.record("rollout/win_rate", float(np.mean(self._win_buffer)))
        super().dump_logs()

    def learn(  # type: ignore[override]
        self: SelfValueDecomposition,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 4,
        tb_log_name: str = "run",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfValueDecomposition:
        """Collect with all worlds one step at a time; after each ``train_freq_episodes`` finished
        episodes (once ``learning_starts`` env steps have passed and ``batch_size`` episodes are
        stored), make ``gradient_steps`` updates.

        :param log_interval: episodes between log dumps
        """
        total_timesteps, callback = self._setup_learn(
            total_timesteps, callback, reset_num_timesteps, tb_log_name, progress_bar
        )
        callback.on_training_start(locals(), globals())
        assert self.env is not None
        episodes_per_round = self.train_freq_episodes or self.n_envs
        while self.num_timesteps < total_timesteps:
            rollout = self.collect_rollouts(
                self.env,
                callback=callback,
                train_freq=self.train_freq,  # type: ignore[arg-type]
                replay_buffer=self.replay_buffer,  # type: ignore[arg-type]
                learning_starts=self.learning_starts,
                log_interval=log_interval,
            )
            if not rollout.continue_training:
                break
            can_train = (
                self.num_timesteps > self.learning_starts and self.replay_buffer.size() >= self.batch_size
            )
            if not can_train:
                self._episodes_since_update = 0
                continue
            self._episodes_since_update += rollout.n_episodes
            rounds, self._episodes_since_update = divmod(self._episodes_since_update, episodes_per_round)
            if rounds and self.gradient_steps > 0:
                self.train(gradient_steps=rounds * self.gradient_steps, batch_size=self.batch_size)
        callback.on_training_end()
        return self

    # ------------------------------------------------------------------------------ training
    def _next_agent_values(
        self, online_next: th.Tensor, target_next: th.Tensor, next_mask: th.Tensor
    ) -> th.Tensor:
        """Per-agent value of the next step, ``(B, T, N)``, maximised over the available actions only."""
        if self.double_q:
            best = masked_argmax(online_next, next_mask)
            return target_next.gather(-1, best.unsqueeze(-1)).squeeze(-1)
        return target_next.masked_fill(~next_mask, -th.inf).max(dim=-1).values

    def compute_targets(self, batch: EpisodeBatch, next_values: th.Tensor) -> th.Tensor:
        """1-step or TD(lambda) targets ``(B, T)`` from the target ``Q_tot`` of each next state."""
        terminated = batch.terminated if self.time_limit_bootstrap else episode_ends(batch.filled)
        if self.td_lambda is None:
            return one_step_targets(batch.rewards, terminated, next_values, self.gamma)
        return td_lambda_targets(batch.rewards, terminated, batch.filled, next_values, self.gamma, self.td_lambda)

    def compute_loss(self, batch: EpisodeBatch) -> tuple[th.Tensor, dict[str, float]]:
        """The training loss of one episode batch and its diagnostics."""
        start = th.full_like(batch.actions[:, :1], -1)
        last_actions = th.cat([start, batch.actions], dim=1)
        # Observations per episode: its transitions plus the last observation.
        n_observations = batch.filled.sum(1).long() + 1
        # The coordination module's inputs depend on the batch alone: built once for both networks.
        features = self.q_net.coordination_features(batch.obs, last_actions)
        q_values, coordination = self.q_net(
            batch.obs, last_actions, batch.alive, lengths=n_observations, features=features
        )
        chosen = q_values[:, :-1].gather(-1, batch.actions.unsqueeze(-1)).squeeze(-1)
        q_total = mix_transitions(self.mixer, chosen, batch.state[:, :-1], batch.filled)
        with th.no_grad():
            target_q_values, _ = self.q_net_target(
                batch.obs,
                last_actions,
                batch.alive,
                lengths=n_observations,
                reuse=coordination,
                features=features,
            )
            next_agent_values = self._next_agent_values(
                q_values[:, 1:].detach(), target_q_values[:, 1:], batch.action_mask[:, 1:]
            )
            next_values = mix_transitions(
                self.mixer_target, next_agent_values, batch.state[:, 1:], batch.filled
            )
            targets = self.compute_targets(batch, next_values)
        n_filled = batch.filled.sum()
        td_error = (q_total - targets) * batch.filled
        td_loss = self.td_loss_coef * (td_error**2).sum() / n_filled
        loss = td_loss + coordination.aux_loss
        diagnostics = {
            "td_loss": td_loss.item(),
            "aux_loss": float(coordination.aux_loss.detach()),
            "td_error_abs": (td_error.abs().sum() / n_filled).item(),
            "q_taken_mean": ((q_total * batch.filled).sum() / n_filled).item(),
            "target_mean": ((targets * batch.filled).sum() / n_filled).item(),
            **{f"graph/{key}": float(value) for key, value in coordination.stats.items()},
        }
        return loss, diagnostics

    def train(self, gradient_steps: int, batch_size: int = 32) -> None:
        """Make ``gradient_steps`` updates, each on ``batch_size`` episodes sampled from the replay.

        :raises FloatingPointError: when the loss or the gradient is not finite (the update is not applied)
        """
        if not hasattr(self, "_logger"):  # train() called before any learn()
            self.set_logger(configure_logger(self.verbose, self.tensorboard_log))
        self.policy.set_training_mode(True)
        self._update_learning_rate(self.policy.optimizer)
        parameters = self.policy.online_parameters()
        max_norm = self.max_grad_norm if self.max_grad_norm is not None else float("inf")
        logs: dict[str, list[float]] = {}
        for _ in range(gradient_steps):
            batch = self.replay_buffer.sample(batch_size)
            loss, diagnostics = self.compute_loss(batch)
            self._check_finite("loss", loss)
            self.policy.optimizer.zero_grad()
            loss.backward()
            grad_norm = th.nn.utils.clip_grad_norm_(parameters, max_norm)
            diagnostics["grad_norm"] = self._check_finite("gradient norm", grad_norm)
            self.policy.optimizer.step()
            self._n_updates += 1
            self._update_targets()
            for key, value in diagnostics.items():
                logs.setdefault(key, []).append(value)
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/loss", float(np.mean(logs["td_loss"])) if logs else float("nan"))
        for key, values in logs.items():
            if key != "td_loss":
                self.logger.record(
                    key if key.startswith("graph/") else f"train/{key}", float(np.mean(values))
                )

    def _optimizers(self) -> list[th.optim.Optimizer]:
        return [self.policy.optimizer]

    def _update_targets(self) -> None:
        if self.tau < 1.0:
            self.policy.soft_update_targets(self.tau)
        elif self._episode_num - self._last_target_update_episode >= self.target_update_interval:
            self.policy.hard_update_targets()
            self._last_target_update_episode = self._episode_num


class QMIX(ValueDecomposition):
    """QMIX (Rashid et al., 2018): recurrent agents and a monotonic mixer, no coordination graph."""

    default_coordination = "none"


class DICG(ValueDecomposition):
    """DICG (Li et al., 2021) as a QMIX baseline: attention graph + GCN messages from the agents' inputs."""

    default_coordination = "dicg"


class GACG(ValueDecomposition):
    """GACG (Duan et al., 2024): group-aware Gaussian coordination graph + GCN messages, QMIX mixing."""

    default_coordination = "gacg"


class G2ACG(ValueDecomposition):
    """G2ACG (2025): GACG's group-aware graph with GATv2 dynamic-attention edge weights and GCN messages."""

    default_coordination = "g2acg"
