"""MADDPG: the straight-through Gumbel-softmax, the target, the actor update, masks, dead agents,
save/load, determinism, bad input and a small learning test."""

from __future__ import annotations

import math

import graphmarl_envs.mpe  # noqa: F401  (registers the batched MPE tasks)
import numpy as np
import pytest
import torch as th
import torch.nn.functional as F
from _easy_navigation import easy_navigation, evaluate, navigation_env, random_team
from _toy_envs import ToyBatchedEnv
from torch import nn

from sb3_graphmarl.adapters import make_joint_vec_env
from sb3_graphmarl.maddpg import MADDPG, MADDPGPolicy, gumbel_softmax_st, maddpg_target
from sb3_graphmarl.maddpg.maddpg import greedy_one_hot, replace_own_action
from sb3_graphmarl.mahgac.policies import MASKED_LOGIT

SMALL = {"net_arch": [32, 32]}


def small_model(env, **kwargs) -> MADDPG:
    kwargs.setdefault("policy_kwargs", SMALL)
    kwargs.setdefault("batch_size", 32)
    kwargs.setdefault("learning_starts", 50)
    kwargs.setdefault("train_freq", 10)
    kwargs.setdefault("learning_rate", 1e-3)
    return MADDPG("MultiInputPolicy", env, seed=0, **kwargs)


@pytest.fixture(scope="module")
def nav_env():
    env = make_joint_vec_env(
        "cooperative_navigation", n_envs=2, seed=0, env_kwargs={"N": 3, "n_max": 3, "max_cycles": 20}
    )
    yield env
    env.close()


def toy_env(**kwargs):
    """Three agents, action 0 legal only for the dead; the simulator raises on any unavailable action."""
    return make_joint_vec_env(
        ToyBatchedEnv(num_worlds=2, n_agents=3, n_actions=5, episode_limit=8, **kwargs), n_envs=2, seed=0
    )


# --------------------------------------------------------------------------- Gumbel-softmax
def test_straight_through_gumbel_softmax_is_one_hot_with_the_softmax_gradient():
    logits = th.tensor([1.0, 0.5, -0.3, 2.0], dtype=th.float64, requires_grad=True)
    noise = th.tensor([0.2, 1.5, 0.0, -0.4], dtype=th.float64)  # logits + noise = [1.2, 2.0, -0.3, 1.6]
    weights = th.tensor([0.3, -1.0, 2.0, 0.5], dtype=th.float64)
    temperature = 0.5
    sample = gumbel_softmax_st(logits, noise, temperature)
    assert sample.tolist() == [0.0, 1.0, 0.0, 0.0]  # argmax of the perturbed logits, not of the logits
    (sample * weights).sum().backward()
    # By hand: p = softmax((z + g) / T); d(w . p)/dz_j = p_j (w_j - sum_k p_k w_k) / T.
    perturbed = [1.2, 2.0, -0.3, 1.6]
    exps = [math.exp(x / temperature) for x in perturbed]
    p = [e / sum(exps) for e in exps]
    mean_w = sum(pk * wk for pk, wk in zip(p, weights.tolist()))
    expected = [pj * (wj - mean_w) / temperature for pj, wj in zip(p, weights.tolist())]
    np.testing.assert_allclose(logits.grad.numpy(), expected, rtol=1e-12)


def test_a_masked_action_is_never_the_one_hot_and_gets_no_gradient():
    logits = th.tensor([[0.0, MASKED_LOGIT, 0.1]], requires_grad=True)
    noise = th.tensor([[0.0, 50.0, 0.0]])  # far more noise than a Gumbel draw ever gives
    sample = gumbel_softmax_st(logits, noise)
    assert sample.tolist() == [[0.0, 0.0, 1.0]]
    (sample * th.tensor([[1.0, 5.0, -1.0]])).sum().backward()
    assert logits.grad[0, 1] == 0 and logits.grad[0, 0] != 0


# ---------------------------------------------------------------------------------- target
def test_maddpg_target_by_hand():
    rewards = th.tensor([[1.0, 2.0], [0.5, -1.0]])
    dones = th.tensor([[0.0], [1.0]])
    next_q = th.tensor([[10.0, 20.0], [30.0, 40.0]])
    th.testing.assert_close(
        maddpg_target(rewards, dones, next_q, 0.9), th.tensor([[10.0, 20.0], [0.5, -1.0]])
    )


def perturb(module: nn.Module, scale: float, seed: int) -> None:
    generator = th.Generator().manual_seed(seed)
    with th.no_grad():
        for parameter in module.parameters():
            parameter.add_(scale * th.randn(parameter.shape, generator=generator))


def test_the_critic_target_uses_the_target_actors_and_the_target_critic(nav_env):
    """Catches a target built with the online actor or the online critic."""
    model = small_model(nav_env, learning_starts=1000)
    model.learn(100)  # fills the replay, no update
    perturb(model.actor_target, 1.0, seed=1)  # targets and online networks now disagree
    perturb(model.critic_target, 0.3, seed=2)
    data = model.replay_buffer.sample(64)
    next_obs = model.policy.prepare_observations(data.next_observations)

    def target_with(actor: nn.Module, critic: nn.Module) -> th.Tensor:
        with th.no_grad():
            next_q = critic(next_obs, greedy_one_hot(actor(next_obs)))
        return data.rewards + model.gamma * (1 - data.dones) * next_q

    expected = target_with(model.actor_target, model.critic_target)
    th.testing.assert_close(model.critic_targets(data), expected)
    # The test can tell the networks apart: with the online actor or critic the targets differ.
    assert not th.allclose(target_with(model.actor, model.critic_target), expected)
    assert not th.allclose(target_with(model.actor_target, model.critic), expected)


def test_polyak_update_moves_the_targets_towards_the_online_networks(nav_env):
    model = small_model(nav_env, tau=0.3)
    perturb(model.critic_target, 0.1, seed=3)
    perturb(model.actor_target, 0.1, seed=4)
    pairs = [
        (online.detach().clone(), target.detach().clone())
        for network, target_network in (
            (model.critic, model.critic_target),
            (model.actor, model.actor_target),
        )
        for online, target in zip(network.parameters(), target_network.parameters(), strict=True)
    ]
    model._update_targets()
    after = [*model.critic_target.parameters(), *model.actor_target.parameters()]
    for (online, target), updated in zip(pairs, after, strict=True):
        th.testing.assert_close(updated, 0.7 * target + 0.3 * online)
    for (online, _), parameter in zip(
        pairs, [*model.critic.parameters(), *model.actor.parameters()], strict=True
    ):
        assert th.equal(parameter, online)


# ----------------------------------------------------------------------------------- actor
def test_each_agent_scores_its_own_actor_action_beside_the_others_replayed_ones():
    replayed = F.one_hot(th.tensor([[0, 1, 2]]), 3).float()
    own = th.full((1, 3, 3), 0.5)
    joint = replace_own_action(replayed, own)
    for i in range(3):
        for j in range(3):
            th.testing.assert_close(joint[0, i, j], own[0, j] if i == j else replayed[0, j])


class OwnActionCritic(nn.Module):
    """``Q_i = c_i . a_i``: agent i's value depends on its own action only, best at ``argmax c_i``."""

    def __init__(self, preference: th.Tensor) -> None:
        super().__init__()
        self.preference = preference

    def forward(self, obs: dict[str, th.Tensor], actions: th.Tensor) -> th.Tensor:
        return (actions * self.preference).sum(-1)


def test_the_actor_update_raises_the_critic_value_of_the_agents_own_action(nav_env):
    """Catches an actor loss of the wrong sign, an own action taken from the replay (no gradient) and
    agent i read off another agent's row of the critic (whose own action is the replay's)."""
    model = small_model(nav_env, learning_starts=1000, policy_logit_reg=0.0, learning_rate=1e-2)
    model.learn(100)
    best = th.tensor([2, 3, 4])  # each agent its own best action
    model.critic = OwnActionCritic(F.one_hot(best, 5).float())
    data = model.replay_buffer.sample(256)
    obs = model.policy.prepare_observations(data.observations)

    def preferred_probability() -> float:  # of the agent that learned least
        with th.no_grad():
            probs = th.softmax(model.actor(obs), dim=-1)  # (B, N, A)
            return probs[:, th.arange(3), best].mean(dim=0).min().item()

    before = preferred_probability()
    for _ in range(40):
        loss = model.actor_loss(obs, data.actions)
        model.actor.optimizer.zero_grad()
        loss.backward()
        model.actor.optimizer.step()
    # (a few states saturate on another action early: the straight-through gradient vanishes there)
    assert preferred_probability() > max(0.8, before + 0.5), (before, preferred_probability())


def test_the_actor_update_uses_the_temperature(nav_env):
    def actor_gradient(temperature: float) -> th.Tensor:
        model = small_model(nav_env, learning_starts=1000, temperature=temperature)
        model.learn(100)
        data = model.replay_buffer.sample(64)
        th.manual_seed(0)  # the same Gumbel noise for both
        model.actor_loss(model.policy.prepare_observations(data.observations), data.actions).backward()
        return th.cat([p.grad.flatten() for p in model.actor.parameters()])

    assert not th.allclose(actor_gradient(1.0), actor_gradient(0.25))


# ----------------------------------------------------------------------- masks, dead agents
def test_masked_actions_are_never_taken():
    env = toy_env()
    model = small_model(env, learning_starts=40)
    model.learn(300)  # the toy simulator raises on an unavailable action
    assert model._n_updates > 0
    obs = env.reset()
    for _ in range(20):
        actions, _ = model.predict(obs)
        mask = obs["action_mask"].astype(bool)
        assert np.take_along_axis(mask, actions[..., None], axis=-1).all()
        obs, *_ = env.step(actions)
    env.close()


def test_dead_agents_contribute_nothing_to_the_losses():
    env = toy_env(death_times=[2, None, None])
    model = small_model(env, learning_starts=1000)
    model.learn(100)
    data = model.replay_buffer.sample(64)
    obs = model.policy.prepare_observations(data.observations)
    obs["alive"][:, 0] = False
    changed = data._replace(rewards=data.rewards + th.tensor([100.0, 0.0, 0.0]))
    th.testing.assert_close(model.critic_loss(changed, obs), model.critic_loss(data, obs))
    # The dead agent's logits reach neither the value term nor the logit penalty of the actor loss.
    logits = model.actor.raw_logits(obs).detach().requires_grad_(True)
    model.actor.raw_logits = lambda _: logits
    model.actor_loss(obs, data.actions).backward()
    assert (logits.grad[:, 0] == 0).all() and logits.grad[:, 1:].abs().sum() > 0


# ---------------------------------------------------------------------- saving, determinism
@pytest.mark.parametrize("share_critic", [True, False])
def test_save_load_gives_identical_actions(nav_env, tmp_path, share_critic):
    model = small_model(nav_env, policy_kwargs={**SMALL, "share_critic": share_critic})
    model.learn(120)
    model.save(tmp_path / "maddpg.zip")
    loaded = MADDPG.load(tmp_path / "maddpg.zip", env=nav_env)
    obs = nav_env.reset()
    np.testing.assert_array_equal(
        model.predict(obs, deterministic=True)[0], loaded.predict(obs, deterministic=True)[0]
    )
    for name, tensor in model.policy.state_dict().items():
        th.testing.assert_close(loaded.policy.state_dict()[name], tensor)
    assert type(loaded.policy) is MADDPGPolicy and loaded.policy.share_critic is share_critic
    loaded.learn(40, reset_num_timesteps=False)


def test_per_agent_critics_are_separate_networks(nav_env):
    shared = small_model(nav_env).critic
    separate = small_model(nav_env, policy_kwargs={**SMALL, "share_critic": False}).critic
    assert len(shared.q_nets) == 1 and len(separate.q_nets) == 3
    assert shared.q_nets[0][0].in_features == separate.q_nets[0][0].in_features + 3  # the one-hot id


def test_seeded_runs_are_deterministic(nav_env):
    def run() -> list[th.Tensor]:
        model = small_model(nav_env, learning_starts=30)
        model.learn(120)
        return [p.detach().clone() for p in model.policy.parameters()]

    for first, second in zip(run(), run(), strict=True):
        th.testing.assert_close(first, second, rtol=0, atol=0)


# ------------------------------------------------------------------------------- bad input
@pytest.mark.parametrize(
    ("kwargs", "error", "message"),
    [
        ({"temperature": 0.0}, ValueError, "temperature"),
        ({"max_grad_norm": -1.0}, ValueError, "max_grad_norm"),
        ({"policy_logit_reg": float("nan")}, ValueError, "policy_logit_reg"),
        ({"gamma": 1.5}, ValueError, "gamma"),
        ({"tau": 0.0}, ValueError, "tau"),
        ({"buffer_size": 1}, ValueError, "buffer_size"),
    ],
)
def test_out_of_range_hyperparameters_are_refused(nav_env, kwargs, error, message):
    with pytest.raises(error, match=message):
        small_model(nav_env, **kwargs)


def test_a_file_of_another_algorithm_is_refused_naming_both(nav_env, tmp_path):
    from sb3_graphmarl.mahgac import MAAC

    MAAC("AttentionPolicy", nav_env, seed=0, batch_size=32).save(tmp_path / "maac.zip")
    with pytest.raises(ValueError, match="saved by MAAC, not by MADDPG"):
        MADDPG.load(tmp_path / "maac.zip")
    small_model(nav_env).save(tmp_path / "maddpg.zip")
    with pytest.raises(ValueError, match="saved by MADDPG, not by MAAC"):
        MAAC.load(tmp_path / "maddpg.zip")


def test_an_env_of_another_team_size_is_refused(nav_env):
    model = small_model(nav_env)
    other = make_joint_vec_env("cooperative_navigation", n_envs=2, seed=0, env_kwargs={"N": 2, "n_max": 2})
    with pytest.raises(ValueError, match="trained with 3 agents but the env has 2"):
        model.set_env(other)
    other.close()


def test_an_env_without_the_joint_layout_is_refused():
    with pytest.raises(ValueError, match="MADDPG"):
        MADDPG("MultiInputPolicy", "CartPole-v1")


def test_nan_observations_are_refused(nav_env):
    model = small_model(nav_env)
    obs = nav_env.reset()
    obs["obs"][0, 0, 0] = np.nan
    with pytest.raises(ValueError, match="obs"):
        model.predict(obs)


# --------------------------------------------------------------------------------- learning
@pytest.mark.slow
def test_maddpg_beats_a_random_team_on_cooperative_navigation():
    th.set_num_threads(1)
    task = easy_navigation(n_agents=2)
    random_rate, _ = random_team(task)
    for seed in (0, 1):  # margins of 0.4 on each of three seeds when this was written
        env = navigation_env(task, seed=seed)
        model = MADDPG(
            "MultiInputPolicy",
            env,
            learning_rate=1e-3,
            buffer_size=20_000,
            learning_starts=400,
            batch_size=128,
            train_freq=1,
            seed=seed,
        )
        model.learn(8_000)
        trained_rate, _ = evaluate(lambda obs, model=model: model.predict(obs, deterministic=True)[0], task)
        env.close()
        assert trained_rate >= random_rate + 0.25, (seed, trained_rate, random_rate)
