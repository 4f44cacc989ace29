"""The centralised soft actor-critic shared by MAHGAC, MAAC and G2ANet, which differ only in their networks.

Discrete-action soft actor-critic for a team, on the joint layout (``make_joint_vec_env``: one VecEnv
slot per team). One training step (:meth:`MultiAgentSoftAC.train`), on a minibatch of team transitions
from the joint replay:

1. **Critic** (:meth:`~MultiAgentSoftAC.critic_loss`; shared by the agents, centralised): for every
   agent ``i``

   ``y_i = r_i + gamma (1 - d) E_{a' ~ pi_target(o')}[ Q_target_i(o', a') - alpha log pi_target(a'_i | o'_i) ]``

   where the other agents' next actions ``a'_-i`` are sampled from the target actor and the expectation
   over agent ``i``'s own next action is exact (the critic gives ``Q_i`` for all of ``i``'s actions in
   one pass); the loss is the mean over live agents of ``(Q_i(o, a) - y_i)^2``.
2. **Actor** (:meth:`~MultiAgentSoftAC.actor_loss`, scored by the critic just updated; shared,
   decentralised): with ``a ~ pi(o)`` for all agents, the counterfactual baseline
   ``b_i = sum_a' pi(a'|o_i) Q_i(o, (a', a_-i))`` and advantage ``A_i = Q_i(o, a) - b_i``, the loss
   ``E[ log pi(a_i|o_i) (alpha log pi(a_i|o_i) - A_i) ]`` (advantage and entropy term held fixed), whose
   gradient is the entropy-regularised policy gradient with a baseline. ``policy_gradient="expected"``
   uses the exact expectation over ``a_i`` instead:
   ``E[ sum_a pi(a|o_i) (alpha log pi(a|o_i) - Q_i(o, (a, a_-i))) ]``.
3. **Temperature** (:meth:`~MultiAgentSoftAC.temperature_loss`): ``alpha`` fixed, or learned towards a
   target entropy (``ent_coef="auto"``).
4. **Targets**: Polyak averaging with ``tau`` of the critic and actor.

Unavailable actions (``action_mask``) have probability exactly 0, in acting, in the random warm-up and in
every expectation. Dead agents (``alive == 0``) are left out of the losses and of the other agents' critics.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
import torch as th
import torch.nn.functional as F
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.noise import ActionNoise
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, Schedule

from sb3_graphmarl.common.joint_layout import random_available_actions
from sb3_graphmarl.common.validation import parse_ent_coef
from sb3_graphmarl.mahgac.buffers import JointReplayBuffer, JointReplayBufferSamples
from sb3_graphmarl.mahgac.joint_learners import JointActorCritic
from sb3_graphmarl.mahgac.policies import MultiAgentSoftACPolicy, mask_logits

POLICY_GRADIENTS = ("sampled", "expected")


def soft_target(
    rewards: th.Tensor,
    dones: th.Tensor,
    next_q_values: th.Tensor,
    next_log_probs: th.Tensor,
    gamma: float,
    ent_coef: th.Tensor | float,
) -> th.Tensor:
    """Soft Bellman target of every agent, exact in the agent's own next action.

    ``y_i = r_i + gamma (1 - d) sum_a pi(a|o'_i) (Q_i(o', (a, a'_-i)) - ent_coef log pi(a|o'_i))``

    :param rewards: ``(B, N)`` per-agent rewards
    :param dones: ``(B, 1)`` terminations (not time-limit truncations)
    :param next_q_values: ``(B, N, A)`` target critic values at the next observation, for all of agent
        ``i``'s actions given the others' sampled next actions
    :param next_log_probs: ``(B, N, A)`` target policy log-probabilities at the next observation
        (unavailable actions: probability 0)
    :param gamma: discount
    :param ent_coef: temperature ``alpha``
    :return: ``(B, N)`` targets
    """
    next_probs = next_log_probs.exp()
    # Where the probability is 0 the product is 0 (masked log-probabilities are finite, never -inf).
    soft_value = (next_probs * (next_q_values - ent_coef * next_log_probs)).sum(dim=-1)
    return rewards + gamma * (1.0 - dones) * soft_value


def masked_mean(values: th.Tensor, weights: th.Tensor) -> th.Tensor:
    """Mean of ``values`` over the entries where ``weights`` (0/1) is 1."""
    return (values * weights).sum() / weights.sum().clamp(min=1.0)


class MultiAgentSoftAC(JointActorCritic):
    """Centralised discrete soft actor-critic for teams (see the module docstring); its subclasses
    :class:`~sb3_graphmarl.mahgac.mahgac.MAHGAC` and :class:`~sb3_graphmarl.mahgac.maac.MAAC` name their
    networks.

    Defaults follow MAAC's published training script (the MAHGAC paper gives no hyperparameters): Adam
    ``1e-3`` for actor and critic, ``tau=0.001``, ``gamma=0.99``, batch 1024, 4 gradient steps every 100
    steps, ``alpha = 1 / reward_scale = 0.01`` on rewards centred and divided by their standard deviation, critic
    weight decay ``1e-3`` (policy kwarg), gradient norms clipped at ``10 N`` (critic) and 0.5 (actor),
    and MAAC's two magnitude penalties of ``1e-3``: on the critic's squared attention logits (summed over
    heads; both HGAT levels for MAHGAC) and on the actor's squared logits.
    ``train_freq`` counts steps of the VecEnv (``n_envs`` team steps each): MAAC's 100 steps over 12
    parallel teams is ``train_freq=8`` with ``n_envs=12``.

    :param policy: an alias of the subclass (``"HGATPolicy"``, ``"AttentionPolicy"``) or a
        :class:`~sb3_graphmarl.mahgac.policies.MultiAgentSoftACPolicy` subclass
    :param env: a joint-layout VecEnv (``make_joint_vec_env``) or its id
    :param learning_rate: learning rate of actor, critic and temperature (float or schedule)
    :param buffer_size: replay capacity in team transitions
    :param learning_starts: team steps of uniformly random (masked) actions before learning
    :param batch_size: minibatch size in team transitions
    :param tau: Polyak coefficient of the target networks
    :param gamma: discount
    :param train_freq: update every ``train_freq`` VecEnv steps (or ``(n, "episode")`` with one env)
    :param gradient_steps: gradient steps per update (-1: as many as VecEnv steps collected)
    :param ent_coef: temperature ``alpha``: a float, or ``"auto"`` / ``"auto_<initial value>"`` to learn it
    :param target_entropy: target policy entropy per agent when learning ``alpha``; ``"auto"``:
        ``0.98 log A`` (SAC-Discrete's choice)
    :param target_update_interval: gradient steps between target updates
    :param policy_gradient: ``"sampled"`` (MAAC: one sampled action per agent with the counterfactual
        baseline) or ``"expected"`` (exact expectation over the agent's actions)
    :param reward_scaling: divide rewards by their standard deviation in the replay (MAAC's reward
        normalisation)
    :param reward_centering: with ``reward_scaling``, subtract their mean first, as MAAC does (where
        episodes end, the end keeps its value: see :class:`~sb3_graphmarl.mahgac.buffers.JointReplayBuffer`);
        without ``reward_scaling`` rewards are used as they come
    :param critic_max_grad_norm: gradient-norm clip of the critic, per agent (multiplied by ``N``)
    :param actor_max_grad_norm: gradient-norm clip of the actor
    :param attention_logit_reg: weight of the critic's attention-logit penalty (0 disables it)
    :param policy_logit_reg: weight of the mean squared actor logit over the available actions
    :param replay_buffer_class: replay buffer class (default :class:`JointReplayBuffer`)
    :param replay_buffer_kwargs: its kwargs
    :param policy_kwargs: kwargs of the policy
    :param stats_window_size: episodes averaged in the rollout logs
    :param tensorboard_log: tensorboard log folder
    :param verbose: 0 silent, 1 info, 2 debug
    :param seed: random seed
    :param device: torch device
    :param _init_setup_model: build the networks at construction
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {}
    learner: ClassVar[str] = "Each soft actor-critic (MAHGAC, MAAC, G2ANet)"
    sized_by_agent_count: ClassVar[str] = "the critic and the agents' one-hot ids are sized by the agent count"
    policy: MultiAgentSoftACPolicy
    replay_buffer: JointReplayBuffer  # type: ignore[assignment]

    def __init__(
        self,
        policy: str | type[MultiAgentSoftACPolicy],
        env: GymEnv | str,
        learning_rate: float | Schedule = 1e-3,
        buffer_size: int = 1_000_000,
        learning_starts: int = 1000,
        batch_size: int = 1024,
        tau: float = 0.001,
        gamma: float = 0.99,
        train_freq: int | tuple[int, str] = 100,
        gradient_steps: int = 4,
        ent_coef: str | float = 0.01,
        target_entropy: str | float = "auto",
        target_update_interval: int = 1,
        policy_gradient: str = "sampled",
        reward_scaling: bool = True,
        reward_centering: bool = True,
        critic_max_grad_norm: float = 10.0,
        actor_max_grad_norm: float = 0.5,
        attention_logit_reg: float = 1e-3,
        policy_logit_reg: float = 1e-3,
        replay_buffer_class: type[ReplayBuffer] | None = None,
        replay_buffer_kwargs: dict[str, Any] | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        _init_setup_model: bool = True,
    ) -> None:
        if policy_gradient not in POLICY_GRADIENTS:
            raise ValueError(f"policy_gradient must be one of {POLICY_GRADIENTS}, got {policy_gradient!r}")
        parse_ent_coef(ent_coef)
        for name, value in (("attention_logit_reg", attention_logit_reg), ("policy_logit_reg", policy_logit_reg)):
            if not value >= 0:
                raise ValueError(f"{name} must be non-negative, got {value}")
        if isinstance(target_entropy, str) and target_entropy != "auto":
            raise ValueError(f"target_entropy must be a float or 'auto', got {target_entropy!r}")
        super().__init__(
            policy, env, learning_rate, buffer_size=buffer_size, learning_starts=learning_starts,
            batch_size=batch_size, tau=tau, gamma=gamma, train_freq=train_freq, gradient_steps=gradient_steps,
            replay_buffer_class=replay_buffer_class, replay_buffer_kwargs=replay_buffer_kwargs,
            policy_kwargs=policy_kwargs, stats_window_size=stats_window_size, tensorboard_log=tensorboard_log,
            verbose=verbose, seed=seed, device=device,
        )
        self.ent_coef = ent_coef
        self.target_entropy = target_entropy
        self.target_update_interval = target_update_interval
        self.policy_gradient = policy_gradient
        self.reward_scaling = reward_scaling
        self.reward_centering = reward_centering
        self.critic_max_grad_norm = critic_max_grad_norm
        self.actor_max_grad_norm = actor_max_grad_norm
        self.attention_logit_reg = attention_logit_reg
        self.policy_logit_reg = policy_logit_reg
        self.log_ent_coef: th.Tensor | None = None
        self.ent_coef_optimizer: th.optim.Adam | None = None
        if _init_setup_model:
            self._setup_model()

    # ----------------------------------------------------------------------------------- setup
    def replay_options(self) -> dict[str, Any]:
        scaling = self.reward_scaling
        return {"reward_scaling": scaling, "reward_centering": scaling and self.reward_centering}

    def _setup_model(self) -> None:
        super()._setup_model()
        self._setup_entropy()

    def _setup_entropy(self) -> None:
        n_actions = self.policy.n_actions
        if self.target_entropy == "auto":
            self.target_entropy = 0.98 * float(np.log(n_actions))
        else:
            self.target_entropy = float(self.target_entropy)
        learned, value = parse_ent_coef(self.ent_coef)
        if learned:
            self.log_ent_coef = th.log(th.ones(1, device=self.device) * value).requires_grad_(True)
            self.ent_coef_optimizer = th.optim.Adam([self.log_ent_coef], lr=self.lr_schedule(1))
        else:
            self.ent_coef_tensor = th.tensor(value, device=self.device)

    def current_ent_coef(self) -> th.Tensor:
        """:return: the temperature ``alpha`` now (detached)"""
        if self.log_ent_coef is not None:
            return self.log_ent_coef.detach().exp()
        return self.ent_coef_tensor

    def _sample_action(
        self, learning_starts: int, action_noise: ActionNoise | None = None, n_envs: int = 1
    ) -> tuple[np.ndarray, np.ndarray]:
        """Before ``learning_starts``, uniformly random **available** actions; then the stochastic policy."""
        if self.num_timesteps < learning_starts:
            actions = random_available_actions(np.asarray(self._last_obs["action_mask"]).astype(bool))  # type: ignore[index]
        else:
            actions, _ = self.predict(self._last_obs, deterministic=False)  # type: ignore[arg-type]
        return actions, actions

    # ------------------------------------------------------------------------------ training
    def critic_targets(self, data: JointReplayBufferSamples, ent_coef: th.Tensor) -> th.Tensor:
        """The soft targets ``y`` of a minibatch (no gradient).

        :param data: the minibatch
        :param ent_coef: temperature
        :return: ``(B, N)`` targets
        """
        with th.no_grad():
            next_obs = self.policy.prepare_observations(data.next_observations)
            next_logits = self.policy.action_logits(next_obs, target=True)
            next_actions = th.distributions.Categorical(logits=next_logits).sample()
            next_q_values = self.critic_target(next_obs, next_actions)
            return soft_target(
                data.rewards,
                data.dones,
                next_q_values,
                F.log_softmax(next_logits, dim=-1),
                self.gamma,
                ent_coef,
            )

    def critic_loss(
        self, data: JointReplayBufferSamples, obs: dict[str, th.Tensor], ent_coef: th.Tensor
    ) -> tuple[th.Tensor, th.Tensor]:
        """The critic's loss on a minibatch: the squared error to the soft targets, averaged over live
        agents, plus the weighted attention-logit penalty.

        :param data: the minibatch
        :param obs: its prepared observations
        :param ent_coef: temperature
        :return: the loss and the unweighted attention-logit penalty
        """
        targets = self.critic_targets(data, ent_coef)
        if self.attention_logit_reg > 0:
            q_values, penalty = self.critic(obs, data.actions, return_logit_penalty=True)
        else:  # critics without attention need not support the penalty
            q_values, penalty = self.critic(obs, data.actions), th.zeros((), device=self.device)
        q_taken = q_values.gather(-1, data.actions.unsqueeze(-1)).squeeze(-1)
        td_loss = masked_mean((q_taken - targets) ** 2, obs["alive"].float())
        return td_loss + self.attention_logit_reg * penalty, penalty

    def actor_loss(self, obs: dict[str, th.Tensor], ent_coef: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        """The policy loss and the per-agent entropies of a minibatch.

        :param obs: prepared joint observations
        :param ent_coef: temperature
        :return: the loss (averaged over live agents) and ``(B, N)`` policy entropies
        """
        raw_logits = self.actor.raw_logits(obs)
        logits = mask_logits(raw_logits, obs["action_mask"])
        log_probs = F.log_softmax(logits, dim=-1)
        probs = log_probs.exp()
        entropy = -(probs * log_probs).sum(dim=-1)
        alive = obs["alive"].float()
        with th.no_grad():
            actions = th.distributions.Categorical(logits=logits).sample()
            q_values = self.critic(obs, actions)  # (B, N, A): Q_i(o, (., a_-i))
        if self.policy_gradient == "expected":
            per_agent = (probs * (ent_coef * log_probs - q_values)).sum(dim=-1)
        else:
            chosen_log_prob = log_probs.gather(-1, actions.unsqueeze(-1)).squeeze(-1)
            q_taken = q_values.gather(-1, actions.unsqueeze(-1)).squeeze(-1)
            baseline = (probs.detach() * q_values).sum(dim=-1)
            advantage = q_taken - baseline
            per_agent = chosen_log_prob * (ent_coef * chosen_log_prob - advantage).detach()
        loss = masked_mean(per_agent, alive)
        if self.policy_logit_reg > 0:
            available = (obs["action_mask"] & obs["alive"].unsqueeze(-1)).float()
            loss = loss + self.policy_logit_reg * masked_mean(raw_logits.square(), available)
        return loss, entropy

    def temperature_loss(self, mean_entropy: th.Tensor) -> th.Tensor:
        """The loss of the learned temperature, which raises ``alpha`` while the policy entropy is below
        the target and lowers it above.

        :param mean_entropy: the policy entropy averaged over live agents (no gradient)
        :return: the loss (a scalar)
        """
        assert self.log_ent_coef is not None, "the temperature is fixed"
        return (self.log_ent_coef * (mean_entropy - self.target_entropy)).sum()

    def train(self, gradient_steps: int, batch_size: int = 100) -> None:
        """Make ``gradient_steps`` updates of critic, actor (and temperature) on ``batch_size`` team steps.

        :raises FloatingPointError: when a loss or a gradient norm is not finite (that network's update is
            not applied; the critic's of the same step is when only the actor diverged)
        """
        self.policy.set_training_mode(True)
        optimizers = [self.actor.optimizer, self.critic.optimizer]
        if self.ent_coef_optimizer is not None:
            optimizers.append(self.ent_coef_optimizer)
        self._update_learning_rate(optimizers)

        logged = ("critic_loss", "actor_loss", "entropy", "attention_logit_penalty", "ent_coef")
        logs: dict[str, list[float]] = {name: [] for name in logged}
        n_agents = self.policy.n_agents
        for _ in range(gradient_steps):
            data = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)
            obs = self.policy.prepare_observations(data.observations)
            ent_coef = self.current_ent_coef()

            critic_loss, attention_penalty = self.critic_loss(data, obs, ent_coef)
            self._descend("critic", critic_loss, self.critic, self.critic_max_grad_norm * n_agents)

            # The actor's advantages come from the critic just updated.
            actor_loss, entropy = self.actor_loss(obs, ent_coef)
            self._descend("actor", actor_loss, self.actor, self.actor_max_grad_norm)
            mean_entropy = masked_mean(entropy.detach(), obs["alive"].float())

            if self.ent_coef_optimizer is not None:
                ent_coef_loss = self.temperature_loss(mean_entropy)
                self.ent_coef_optimizer.zero_grad()
                ent_coef_loss.backward()
                self.ent_coef_optimizer.step()
                logs.setdefault("ent_coef_loss", []).append(ent_coef_loss.item())

            self._n_updates += 1
            if self._n_updates % self.target_update_interval == 0:
                self._update_targets()
            for name, value in (
                ("critic_loss", critic_loss),
                ("actor_loss", actor_loss),
                ("entropy", mean_entropy),
                ("attention_logit_penalty", attention_penalty),
                ("ent_coef", ent_coef),
            ):
                logs[name].append(value.item())

        self._record_train_logs(logs)

    # ------------------------------------------------------------------------------ saving
    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        state_dicts, _ = super()._get_torch_save_params()
        if self.ent_coef_optimizer is not None:
            return state_dicts + ["ent_coef_optimizer"], ["log_ent_coef"]
        return state_dicts, ["ent_coef_tensor"]
