"""MAHGAC and MAAC: network shapes, node-wise HGAT, masks, soft target, temperature, save/load, errors."""

from __future__ import annotations

import math
import pickle

import graphmarl_envs.mpe  # noqa: F401  (registers the batched MPE tasks)
import numpy as np
import pytest
import torch as th
import torch.nn.functional as F
from _toy_envs import ToyBatchedEnv
from gymnasium import spaces
from stable_baselines3.common.save_util import save_to_pkl
from stable_baselines3.common.vec_env import VecEnvWrapper

from sb3_graphmarl.adapters import make_joint_vec_env, make_shared_vec_env
from sb3_graphmarl.mahgac.buffers import JointReplayBuffer
from sb3_graphmarl.mahgac.maac import MAAC
from sb3_graphmarl.mahgac.mahgac import MAHGAC, soft_target
from sb3_graphmarl.mahgac.policies import (
    MASKED_LOGIT,
    AttentionCritic,
    HGATCritic,
    MAACPolicy,
    MAHGACPolicy,
    agent_inputs,
    others_visible,
    state_action_nodes,
)
from sb3_graphmarl.nn.hgat import HGAT

SMALL = {"hidden_dim": 32, "n_heads": 2}
SMALL_POLICIES = {
    MAHGAC: {"features_extractor_kwargs": SMALL, "critic_kwargs": SMALL, "net_arch": [32]},
    MAAC: {"features_extractor_kwargs": {"hidden_dim": 32, "features_dim": 32}, "critic_kwargs": SMALL},
}
POLICY_NAMES = {MAHGAC: "HGATPolicy", MAAC: "AttentionPolicy"}


def small_model(cls: type[MAHGAC], env, **kwargs) -> MAHGAC:
    kwargs.setdefault("policy_kwargs", SMALL_POLICIES[cls])
    kwargs.setdefault("batch_size", 32)
    kwargs.setdefault("learning_starts", 50)
    kwargs.setdefault("train_freq", 10)
    kwargs.setdefault("gradient_steps", 1)
    return cls(POLICY_NAMES[cls], env, seed=0, **kwargs)


def to_tensors(obs: dict[str, np.ndarray]) -> dict[str, th.Tensor]:
    return {key: th.as_tensor(value) for key, value in obs.items()}


@pytest.fixture(scope="module")
def graph_env():
    env = make_joint_vec_env(
        "cooperative_navigation", n_envs=2, seed=0, env_kwargs={"N": 3, "n_max": 5, "max_cycles": 20}
    )
    yield env
    env.close()


@pytest.fixture(scope="module")
def flat_env():
    env = make_joint_vec_env(
        "cooperative_navigation", n_envs=2, seed=0, env_kwargs={"N": 3, "max_cycles": 20, "graph_obs": False}
    )
    yield env
    env.close()


@pytest.mark.parametrize("cls", [MAHGAC, MAAC])
@pytest.mark.parametrize("env_name", ["graph_env", "flat_env"])
def test_actor_and_critic_shapes(cls, env_name, request):
    env = request.getfixturevalue(env_name)
    model = small_model(cls, env)
    policy = model.policy
    obs = policy.prepare_observations(to_tensors(env.reset()))
    logits = policy.action_logits(obs)
    actions = th.zeros(2, 3, dtype=th.long)
    assert logits.shape == (2, 3, 5)
    assert model.critic(obs, actions).shape == (2, 3, 5)
    assert model.critic_target(obs, actions).shape == (2, 3, 5)
    expected_critic = HGATCritic if cls is MAHGAC else AttentionCritic
    assert isinstance(model.critic, expected_critic)
    # The graph view reaches the HGAT critic's private nodes only when the env has one.
    assert policy.has_entity_graph == (env_name == "graph_env")
    assert set(policy.observation_keys) <= set(env.observation_space.spaces)


@pytest.mark.parametrize("cls", [MAHGAC, MAAC])
@pytest.mark.parametrize("agent_id", [True, False])
def test_agent_ids_let_the_shared_networks_tell_identical_agents_apart(cls, agent_id, flat_env):
    policy_kwargs = {**SMALL_POLICIES[cls], "agent_id": agent_id}
    model = small_model(cls, flat_env, policy_kwargs=policy_kwargs)
    obs = model.policy.prepare_observations(to_tensors(flat_env.reset()))
    # Every agent sees the same observation and takes the same action: only the id tells them apart.
    obs["obs"] = obs["obs"][:, :1].expand_as(obs["obs"]).clone()
    actions = th.zeros(2, 3, dtype=th.long)
    with th.no_grad():
        logits, q_values = model.policy.action_logits(obs), model.critic(obs, actions)
    for values in (logits, q_values):
        assert th.allclose(values[:, 0], values[:, 1]) != agent_id
    assert model.policy._get_constructor_parameters()["agent_id"] == agent_id


def test_critic_depends_on_the_other_agents_actions_not_on_its_own(graph_env):
    model = small_model(MAHGAC, graph_env)
    obs = model.policy.prepare_observations(to_tensors(graph_env.reset()))
    actions = th.zeros(2, 3, dtype=th.long)
    base = model.critic(obs, actions)
    own = actions.clone()
    own[:, 0] = 3
    other = actions.clone()
    other[:, 1] = 3
    with th.no_grad():
        # Q_0(o, (., a_-0)) gives all of agent 0's actions: changing a_0 changes nothing for agent 0.
        th.testing.assert_close(model.critic(obs, own)[:, 0], base[:, 0])
        assert not th.allclose(model.critic(obs, other)[:, 0], base[:, 0])


@pytest.mark.parametrize("keys", [("obs",), ("obs", "entities")])
def test_maacs_critic_reads_each_agent_as_its_actor_does(graph_env, keys):
    extractor = {**SMALL_POLICIES[MAAC]["features_extractor_kwargs"], "keys": keys}
    model = small_model(MAAC, graph_env, policy_kwargs={**SMALL_POLICIES[MAAC], "features_extractor_kwargs": extractor})
    assert model.critic.input_keys == keys
    obs = model.policy.prepare_observations(to_tensors(graph_env.reset()))
    entity_width = int(np.prod(obs["entities"].shape[2:]))
    width = obs["obs"].shape[-1] + (entity_width if "entities" in keys else 0)
    assert model.critic.state_encoder[0].in_features == width
    # agent i's critic input is agent i's own entries (not another agent's, which attention would hide)
    inputs = agent_inputs(obs, keys)
    expected = [obs["obs"][1, 2]] + ([obs["entities"][1, 2].flatten()] if "entities" in keys else [])
    th.testing.assert_close(inputs[1, 2], th.cat(expected))
    actions = th.zeros(2, 3, dtype=th.long)
    moved = dict(obs, entities=obs["entities"].clone())
    moved["entities"][:, 0] += 0.5  # what agent 0 sees of the others and the landmarks, its own obs kept
    with th.no_grad():
        changed = not th.allclose(model.critic(moved, actions)[:, 0], model.critic(obs, actions)[:, 0])
        assert changed == ("entities" in keys)
        assert changed == (not th.allclose(model.actor(moved)[:, 0], model.actor(obs)[:, 0]))


@pytest.mark.parametrize("fixed_private_layout", [False, True])
def test_node_wise_hgat_equals_hgat_with_each_agent_as_query(fixed_private_layout):
    th.manual_seed(0)
    batch, n_agents, n_private, width = 4, 3, 5, 6
    hgat = HGAT(width, n_groups=4, hidden_dim=16, n_heads=2)
    ego = th.randn(batch, n_agents, width - 2)  # narrower inputs count as zero-padded
    shared = th.randn(batch, n_agents, width)
    shared_group = th.ones(batch, n_agents, dtype=th.long)
    alive = th.tensor([[1, 1, 1], [1, 0, 1], [1, 1, 0], [0, 1, 1]], dtype=th.bool)
    visible = alive.unsqueeze(1) & ~th.eye(n_agents, dtype=th.bool)
    private = th.randn(batch, n_agents, n_private, 3)
    slot_groups = (2, 3, 2, 3, 3)
    if fixed_private_layout:
        private_group = th.tensor(slot_groups).expand(batch, n_agents, -1)
    else:
        private_group = th.randint(2, 4, (batch, n_agents, n_private))
    private_mask = th.rand(batch, n_agents, n_private) > 0.3
    with th.no_grad():
        given_groups = slot_groups if fixed_private_layout else private_group
        out = hgat.node_wise(ego, shared, visible, 1, private, private_mask, given_groups)
        for i in range(n_agents):
            entities = th.cat(
                [F.pad(ego[:, i : i + 1], (0, 2)), shared, F.pad(private[:, i], (0, width - 3))], dim=1
            )
            mask = th.cat([th.ones(batch, 1, dtype=th.bool), visible[:, i], private_mask[:, i]], dim=1)
            group = th.cat([th.zeros(batch, 1, dtype=th.long), shared_group, private_group[:, i]], dim=1)
            th.testing.assert_close(out[:, i], hgat(entities, mask, group), atol=1e-5, rtol=1e-5)


def test_soft_target_matches_a_hand_computation():
    rewards = th.tensor([[1.0, -1.0], [0.5, 0.0]])
    dones = th.tensor([[0.0], [1.0]])
    probs = th.tensor([[[0.5, 0.5, 0.0], [0.2, 0.3, 0.5]], [[1.0, 0.0, 0.0], [0.1, 0.1, 0.8]]])
    log_probs = th.log(probs).clamp(min=MASKED_LOGIT)
    next_q = th.tensor([[[2.0, 4.0, 100.0], [1.0, 0.0, -1.0]], [[3.0, 3.0, 3.0], [9.0, 9.0, 9.0]]])
    gamma, alpha = 0.9, 0.1
    # World 0, agent 0: 0.5 (2 - 0.1 ln .5) + 0.5 (4 - 0.1 ln .5); the masked action (Q = 100) counts for 0.
    v00 = 0.5 * (2 - alpha * math.log(0.5)) + 0.5 * (4 - alpha * math.log(0.5))
    v01 = (
        0.2 * (1 - alpha * math.log(0.2))
        + 0.3 * (0 - alpha * math.log(0.3))
        + 0.5 * (-1 - alpha * math.log(0.5))
    )
    expected = th.tensor([[1.0 + gamma * v00, -1.0 + gamma * v01], [0.5, 0.0]])  # world 1 terminated
    th.testing.assert_close(soft_target(rewards, dones, next_q, log_probs, gamma, alpha), expected)


def test_critic_targets_use_the_target_networks_and_the_soft_target(graph_env):
    model = small_model(MAHGAC, graph_env, learning_starts=0, gamma=0.8)
    model.learn(60)
    data = model.replay_buffer.sample(16)
    alpha = th.tensor(0.3)
    th.manual_seed(7)
    targets = model.critic_targets(data, alpha)
    th.manual_seed(7)
    with th.no_grad():
        next_obs = model.policy.prepare_observations(data.next_observations)
        logits = model.actor_target(next_obs)
        next_actions = th.distributions.Categorical(logits=logits).sample()
        next_q = model.critic_target(next_obs, next_actions)
        log_probs = F.log_softmax(logits, dim=-1)
        by_hand = data.rewards + 0.8 * (1 - data.dones) * (log_probs.exp() * (next_q - 0.3 * log_probs)).sum(
            -1
        )
    th.testing.assert_close(targets, by_hand)


@pytest.mark.parametrize("policy_gradient", ["sampled", "expected"])
def test_actor_loss_matches_a_hand_computation(graph_env, policy_gradient):
    model = small_model(MAHGAC, graph_env, policy_gradient=policy_gradient, policy_logit_reg=0.0)
    obs = model.policy.prepare_observations(to_tensors(graph_env.reset()))
    alpha = th.tensor(0.2)
    th.manual_seed(3)
    loss, entropy = model.actor_loss(obs, alpha)
    th.manual_seed(3)
    with th.no_grad():
        logits = model.actor(obs)
        log_probs = F.log_softmax(logits, dim=-1)
        actions = th.distributions.Categorical(logits=logits).sample()
        q = model.critic(obs, actions)
        if policy_gradient == "expected":
            by_hand = (log_probs.exp() * (alpha * log_probs - q)).sum(-1).mean()
        else:
            chosen = log_probs.gather(-1, actions[..., None])[..., 0]
            advantage = q.gather(-1, actions[..., None])[..., 0] - (log_probs.exp() * q).sum(-1)
            by_hand = (chosen * (alpha * chosen - advantage)).mean()
    th.testing.assert_close(loss.detach(), by_hand)
    th.testing.assert_close(entropy.detach(), -(log_probs.exp() * log_probs).sum(-1))
    loss.backward()
    assert all(p.grad is None for p in model.critic.parameters())
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in model.actor.parameters())


def test_actor_logit_penalty_covers_the_available_actions_only(graph_env):
    plain = small_model(MAHGAC, graph_env, policy_logit_reg=0.0)
    penalised = small_model(MAHGAC, graph_env, policy_logit_reg=0.5)
    penalised.policy.load_state_dict(plain.policy.state_dict())
    obs = plain.policy.prepare_observations(to_tensors(graph_env.reset()))
    obs["action_mask"][:, 0, 1:] = False  # agent 0 may only wait
    alpha = th.tensor(0.1)
    th.manual_seed(3)
    base, _ = plain.actor_loss(obs, alpha)
    th.manual_seed(3)
    loss, _ = penalised.actor_loss(obs, alpha)
    with th.no_grad():
        raw = plain.actor.raw_logits(obs)
    th.testing.assert_close(loss.detach(), base.detach() + 0.5 * raw[obs["action_mask"]].square().mean())


def test_attention_critic_logit_penalty_matches_a_hand_computation():
    th.manual_seed(0)
    critic = AttentionCritic(obs_dim=4, n_actions=3, hidden_dim=8, n_heads=2)
    alive = th.ones(5, 3, dtype=th.bool)
    alive[1, 2] = False
    obs = {"obs": th.randn(5, 3, 4), "alive": alive}
    actions = th.randint(0, 3, (5, 3))
    q_values, penalty = critic(obs, actions, return_logit_penalty=True)
    th.testing.assert_close(q_values, critic(obs, actions))
    with th.no_grad():
        query = critic.selector(critic.state_encoder(obs["obs"])).view(5, 3, 2, 4)
        key = critic.key(critic.state_action_encoder(state_action_nodes(obs["obs"], actions, alive, 3)))
        logits = th.einsum("bihk,bjhk->bhij", query, key.view(5, 3, 2, 4)) / 2.0
        visible = others_visible(alive)
        by_hand = sum(logits[:, head][visible].square().mean() for head in range(2))
    th.testing.assert_close(penalty.detach(), by_hand)


def test_hgat_critic_logit_penalty_reaches_both_attention_levels(graph_env):
    model = small_model(MAHGAC, graph_env)
    obs = model.policy.prepare_observations(to_tensors(graph_env.reset()))
    actions = th.zeros(obs["alive"].shape, dtype=th.long)
    q_values, penalty = model.critic(obs, actions, return_logit_penalty=True)
    th.testing.assert_close(q_values, model.critic(obs, actions))
    assert penalty.item() > 0
    penalty.backward()
    hgat = model.critic.hgat
    for parameter in (hgat.agent_query.weight, hgat.agent_key, hgat.group_query.weight, hgat.group_key.weight):
        assert parameter.grad is not None and parameter.grad.abs().sum() > 0
    assert all(p.grad is None or p.grad.abs().sum() == 0 for p in model.critic.q_head.parameters())


def masked_toy_env():
    return make_joint_vec_env(
        ToyBatchedEnv(num_worlds=2, n_agents=3, n_actions=5, episode_limit=8), n_envs=2, seed=0
    )


@pytest.mark.parametrize("cls", [MAHGAC, MAAC])
def test_masked_actions_are_never_taken(cls):
    # The toy simulator raises on any unavailable action (blocked actions, non-no-ops of dead agents),
    # through the random warm-up and the learned policy alike.
    env = masked_toy_env()
    model = small_model(cls, env, learning_starts=40)
    model.learn(300)
    obs = env.reset()
    for _ in range(20):
        actions, _ = model.predict(obs)
        mask = obs["action_mask"].astype(bool)
        assert np.take_along_axis(mask, actions[..., None], axis=-1).all()
        obs, *_ = env.step(actions)
    prepared = model.policy.prepare_observations(to_tensors(obs))
    probs = th.softmax(model.policy.action_logits(prepared), dim=-1)
    assert (probs[~prepared["action_mask"]] == 0).all()
    env.close()


@pytest.mark.parametrize(("target_entropy", "direction"), [(2.0, 1.0), (0.0, -1.0)])
def test_temperature_moves_towards_the_target_entropy(graph_env, target_entropy, direction):
    # log 5 = 1.61 is the largest entropy: a target above it raises alpha, a target of 0 lowers it.
    model = small_model(
        MAHGAC,
        graph_env,
        ent_coef="auto_0.5",
        target_entropy=target_entropy,
        learning_rate=1e-2,
        learning_starts=40,
        gradient_steps=4,
    )
    before = model.current_ent_coef().item()
    model.learn(200)
    after = model.current_ent_coef().item()
    assert direction * (after - before) > 0.05


def test_auto_target_entropy_and_fixed_temperature(graph_env):
    model = small_model(MAHGAC, graph_env, ent_coef="auto")
    assert model.target_entropy == pytest.approx(0.98 * math.log(5))
    assert model.current_ent_coef().item() == pytest.approx(1.0)
    fixed = small_model(MAHGAC, graph_env, ent_coef=0.2)
    fixed.learn(100)
    assert fixed.current_ent_coef().item() == pytest.approx(0.2)


@pytest.mark.parametrize("cls", [MAHGAC, MAAC])
def test_save_load_round_trip(cls, graph_env, tmp_path):
    model = small_model(cls, graph_env, ent_coef="auto")
    model.learn(120)
    path = tmp_path / "model.zip"
    model.save(path)
    loaded = cls.load(path, env=graph_env)
    obs = graph_env.reset()
    np.testing.assert_array_equal(
        model.predict(obs, deterministic=True)[0], loaded.predict(obs, deterministic=True)[0]
    )
    for name, tensor in model.policy.state_dict().items():
        th.testing.assert_close(loaded.policy.state_dict()[name], tensor)
    assert loaded.current_ent_coef().item() == pytest.approx(model.current_ent_coef().item())
    assert type(loaded.policy) is type(model.policy)
    loaded.learn(60, reset_num_timesteps=False)


def test_replay_buffer_round_trip(graph_env, tmp_path):
    model = small_model(MAHGAC, graph_env)
    model.learn(120)
    model.save_replay_buffer(tmp_path / "buffer")
    other = small_model(MAHGAC, graph_env)
    other.load_replay_buffer(tmp_path / "buffer.pkl")
    assert other.replay_buffer.size() == model.replay_buffer.size() > 0
    for key, stored in model.replay_buffer.observations.items():
        np.testing.assert_array_equal(other.replay_buffer.observations[key], stored)
    other.learn(60, reset_num_timesteps=False)
    assert other.replay_buffer.size() > model.replay_buffer.size()
    save_to_pkl(tmp_path / "other.pkl", {"not": "a buffer"})  # a pickle of something else is refused
    with pytest.raises(TypeError, match="JointReplayBuffer"):
        other.load_replay_buffer(tmp_path / "other.pkl")
    bigger_team = make_joint_vec_env(
        "cooperative_navigation", n_envs=2, seed=0, env_kwargs={"N": 5, "n_max": 5, "max_cycles": 20}
    )
    wrong_team_size = r"does not fit this model \(observation 'action_mask' of shape \(3, 5\) in the buffer, \(5, 5\)"
    with pytest.raises(ValueError, match=wrong_team_size):
        small_model(MAHGAC, bigger_team).load_replay_buffer(tmp_path / "buffer.pkl")


def test_smoke_check_of_the_issue(flat_env, tmp_path):
    path = tmp_path / "model.zip"
    for cls in (MAHGAC, MAAC):
        policy = "HGATPolicy" if cls is MAHGAC else "AttentionPolicy"
        model = cls(policy, flat_env, seed=0, learning_starts=100, batch_size=64, verbose=0).learn(600)
        model.save(path)
        loaded = cls.load(path, env=flat_env)
        assert loaded.num_timesteps == 600 and isinstance(
            loaded.policy, MAHGACPolicy if cls is MAHGAC else MAACPolicy
        )


@pytest.mark.parametrize("cls", [MAHGAC, MAAC])
def test_seeded_runs_are_deterministic(cls, graph_env):
    def run() -> list[th.Tensor]:
        model = small_model(cls, graph_env, learning_starts=30)
        model.learn(120)
        return [p.detach().clone() for p in model.policy.parameters()]

    for first, second in zip(run(), run()):
        th.testing.assert_close(first, second)


def test_joint_replay_stores_teams_and_scales_rewards():
    space = spaces.Dict(
        {
            "obs": spaces.Box(-1, 1, (2, 3), np.float32),
            "action_mask": spaces.Box(0, 1, (2, 4), np.int8),
            "alive": spaces.Box(0, 1, (2,), np.int8),
            "state": spaces.Box(-1, 1, (6,), np.float32),
        }
    )
    buffer = JointReplayBuffer(
        10,
        space,
        spaces.MultiDiscrete([4, 4]),
        device="cpu",
        n_envs=1,
        observation_keys=("obs", "action_mask", "alive"),
        reward_scaling=True,
    )
    assert "state" not in buffer.observations and buffer.observations["action_mask"].dtype == np.int8
    rng = np.random.default_rng(0)
    rewards = []
    for step in range(6):
        obs = {key: rng.uniform(0, 1, (1, *s.shape)).astype(s.dtype) for key, s in space.spaces.items()}
        reward = np.array([float(step)], np.float32)
        info = {"agent_rewards": [step, -2 * step]} if step % 2 else {}
        buffer.add(
            obs,
            obs,
            np.array([[step % 4, 1]]),
            reward,
            np.array([step == 5]),
            [{**info, "TimeLimit.truncated": False}],
        )
        rewards.append([step, -2 * step] if step % 2 else [step, step])
    stored = np.array(rewards, dtype=np.float64)
    np.testing.assert_allclose(buffer.reward_std(), stored.std(axis=0), rtol=1e-6)
    sample = buffer.sample(8)
    assert sample.actions.shape == (8, 2) and sample.rewards.shape == (8, 2) and sample.dones.shape == (8, 1)
    assert sample.observations["obs"].shape == (8, 2, 3)


@pytest.mark.parametrize("centering", [False, True])
def test_joint_replay_scales_sampled_rewards_as_maac_does(centering):
    space = spaces.Dict({"obs": spaces.Box(-1, 1, (2, 3), np.float32), "alive": spaces.Box(0, 1, (2,), np.int8)})
    buffer = JointReplayBuffer(
        10, space, spaces.MultiDiscrete([4, 4]), device="cpu", reward_scaling=True, reward_centering=centering,
        discount=0.9,
    )
    stored = np.array([[1.0, -4.0], [3.0, 0.0], [8.0, -2.0]])
    for step, rewards in enumerate(stored):
        obs = {key: np.zeros((1, *s.shape), s.dtype) for key, s in space.spaces.items()}
        info = {"agent_rewards": list(rewards), "TimeLimit.truncated": False}
        buffer.add(obs, obs, np.array([[step, 0]]), np.array([0.0]), np.array([False]), [info])
    sample = buffer._get_samples(np.array([0, 1, 2]))
    row_of_step = sample.actions[:, 0].numpy()  # the action of agent 0 was the step
    shift = stored.mean(axis=0) if centering else 0.0
    np.testing.assert_allclose(
        sample.rewards.numpy(), ((stored - shift) / stored.std(axis=0))[row_of_step], rtol=1e-6
    )


def test_reward_centering_needs_reward_scaling_and_the_discount():
    space = spaces.Dict({"obs": spaces.Box(-1, 1, (2, 3), np.float32)})
    with pytest.raises(ValueError, match="reward_centering=True needs reward_scaling=True"):
        JointReplayBuffer(10, space, spaces.MultiDiscrete([4, 4]), device="cpu", reward_centering=True)
    for discount in (None, 1.0):
        with pytest.raises(ValueError, match="needs the learner's discount"):
            JointReplayBuffer(
                10, space, spaces.MultiDiscrete([4, 4]), device="cpu", reward_scaling=True,
                reward_centering=True, discount=discount,
            )


def test_reward_centering_moves_every_return_by_one_constant():
    """Centred rewards rank episodes as the uncentred ones do, also where episodes end early: a terminal
    transition carries the centred value of what follows an end, a truncation does not (it bootstraps)."""
    gamma = 0.9
    space = spaces.Dict({"obs": spaces.Box(-1, 1, (2, 3), np.float32), "alive": spaces.Box(0, 1, (2,), np.int8)})
    buffer = JointReplayBuffer(
        20, space, spaces.MultiDiscrete([8, 8]), device="cpu", reward_scaling=True, reward_centering=True,
        discount=gamma,
    )
    # (rewards, truncated) of three episodes: two end (after 2 and 4 steps), one is cut off by the time limit
    episodes = [([-1.0, -1.0], False), ([-1.0, -2.0, -0.5, -1.0], False), ([-3.0, -2.0, -1.0], True)]
    obs = {key: np.zeros((1, *s.shape), s.dtype) for key, s in space.spaces.items()}
    step = 0
    for rewards, truncated in episodes:
        for t, reward in enumerate(rewards):
            last = t == len(rewards) - 1
            info = {"TimeLimit.truncated": last and truncated}
            buffer.add(obs, obs, np.array([[step, 0]]), np.array([reward]), np.array([last]), [info])
            step += 1
    all_rewards = np.concatenate([rewards for rewards, _ in episodes])
    mean, std = all_rewards.mean(), all_rewards.std()
    sample = buffer._get_samples(np.arange(step))
    sampled = np.empty(step)
    sampled[sample.actions[:, 0].numpy()] = sample.rewards[:, 0].numpy()
    start = 0
    for rewards, truncated in episodes:
        centred = sampled[start:start + len(rewards)]
        start += len(rewards)
        if truncated:
            np.testing.assert_allclose(centred, (np.array(rewards) - mean) / std, rtol=1e-5)
            continue
        discounts = gamma ** np.arange(len(rewards))
        np.testing.assert_allclose(
            discounts @ centred, discounts @ np.array(rewards) / std - mean / (std * (1 - gamma)), rtol=1e-5
        )


@pytest.mark.parametrize("steps", [3, 10, 13])  # part-filled, exactly full, wrapped around
def test_joint_replay_pickles_only_what_it_holds(steps):
    space = spaces.Dict(
        {"obs": spaces.Box(-1, 1, (2, 64), np.float32), "alive": spaces.Box(0, 1, (2,), np.int8)}
    )
    buffer = JointReplayBuffer(20, space, spaces.MultiDiscrete([4, 4]), device="cpu", n_envs=2)
    rng = np.random.default_rng(0)

    def add(target: JointReplayBuffer, step: int) -> None:
        obs = {key: rng.uniform(0, 1, (2, *s.shape)).astype(s.dtype) for key, s in space.spaces.items()}
        done = np.array([step % 4 == 3] * 2)
        infos = [{"TimeLimit.truncated": step % 8 == 7}] * 2
        target.add(obs, obs, rng.integers(0, 4, (2, 2)), np.ones(2, np.float32), done, infos)

    for step in range(steps):
        add(buffer, step)
    restored = pickle.loads(pickle.dumps(buffer))
    held = min(steps, buffer.buffer_size)
    assert (restored.pos, restored.full, restored.size()) == (buffer.pos, buffer.full, held)
    for name in ("actions", "rewards", "dones", "timeouts"):
        np.testing.assert_array_equal(getattr(restored, name), getattr(buffer, name))
    for store in ("observations", "next_observations"):
        for key, value in getattr(buffer, store).items():
            np.testing.assert_array_equal(getattr(restored, store)[key], value)
    np.testing.assert_allclose(restored.reward_std(), buffer.reward_std())
    # The pickle holds the written rows and the object's other fields, never the unwritten rows.
    stores = [buffer.actions, buffer.rewards, buffer.dones, buffer.timeouts]
    stores += [*buffer.observations.values(), *buffer.next_observations.values()]
    row_bytes = sum(store[0].nbytes for store in stores)
    assert held * row_bytes < len(pickle.dumps(buffer)) < held * row_bytes + 4096
    add(restored, steps)  # and it goes on filling where it stopped
    assert restored.size() == min(steps + 1, buffer.buffer_size)
    whole = JointReplayBuffer.__new__(JointReplayBuffer)  # a pickle of whole stores (older checkpoints)
    whole.__setstate__(buffer.__dict__.copy())
    np.testing.assert_array_equal(whole.observations["obs"], buffer.observations["obs"])


def test_bad_input_raises_clear_errors(graph_env):
    with pytest.raises(ValueError, match="policy_gradient"):
        MAHGAC("HGATPolicy", graph_env, policy_gradient="reinforce")
    with pytest.raises(ValueError, match="ent_coef"):
        MAHGAC("HGATPolicy", graph_env, ent_coef="learned")
    with pytest.raises(ValueError, match="attention_logit_reg must be non-negative"):
        MAHGAC("HGATPolicy", graph_env, attention_logit_reg=-1.0)
    with pytest.raises(ValueError, match="Policy AttentionPolicy unknown"):
        MAHGAC("AttentionPolicy", graph_env)
    # One slot per agent (Discrete actions) is not the joint layout.
    per_agent = make_shared_vec_env("cooperative_navigation", n_envs=1, env_kwargs={"N": 3})
    with pytest.raises(ValueError, match="joint multi-agent layout.*make_joint_vec_env"):
        MAHGAC("HGATPolicy", per_agent)
    missing_masks = spaces.Dict({"obs": spaces.Box(-1, 1, (3, 4), np.float32)})
    with pytest.raises(ValueError, match="lacks the keys"):
        MAHGACPolicy(missing_masks, spaces.MultiDiscrete([5, 5, 5]), lambda _: 1e-3)
    with pytest.raises(ValueError, match="same number of actions"):
        MAACPolicy(graph_env.observation_space, spaces.MultiDiscrete([5, 5, 4]), lambda _: 1e-3)


def test_callbacks_and_logger(graph_env, tmp_path):
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.logger import configure

    class CountSteps(BaseCallback):
        calls = 0

        def _on_step(self) -> bool:
            CountSteps.calls += 1
            return self.num_timesteps < 100  # stops training early

    model = small_model(MAHGAC, graph_env, learning_starts=20)
    model.set_logger(configure(str(tmp_path), ["csv"]))
    model.learn(1_000, callback=CountSteps(), log_interval=1)
    assert CountSteps.calls == 50 and model.num_timesteps == 100
    header = (tmp_path / "progress.csv").read_text().splitlines()[0].split(",")
    assert {"train/critic_loss", "train/actor_loss", "train/ent_coef", "rollout/success_rate"} <= set(header)


class CorruptAfter(VecEnvWrapper):
    """Puts a NaN into the observations (``"obs"``) or the reward of team 1 from the ``steps``-th step on."""

    def __init__(self, venv, what: str, steps: int = 30) -> None:
        super().__init__(venv)
        self.what, self.steps, self.n_steps = what, steps, 0

    def reset(self):
        return self.venv.reset()

    def step_wait(self):
        obs, rewards, dones, infos = self.venv.step_wait()
        self.n_steps += 1
        if self.n_steps >= self.steps:
            if self.what == "obs":
                obs["obs"][1, 0, 0] = np.nan
            else:
                rewards = rewards.astype(np.float64)
                rewards[1] = np.nan
                for info in infos:
                    info.pop("agent_rewards", None)
        return obs, rewards, dones, infos


@pytest.mark.parametrize(
    ("what", "message"),
    [
        ("obs", r"in next observation 'obs' of env slot\(s\) \[1\]"),
        ("reward", r"in env output 'reward' of env slot\(s\) \[1\]"),
    ],
)
def test_nan_from_the_env_is_refused_before_it_is_stored(flat_env, what, message):
    model = small_model(MAAC, CorruptAfter(flat_env, what))
    with pytest.raises(ValueError, match=message):
        model.learn(200)
    assert model.num_timesteps == 30 * flat_env.num_envs  # stopped at the step the NaN came in
    stored = model.replay_buffer.size()
    for key, values in model.replay_buffer.observations.items():
        assert np.isfinite(values[:stored].astype(np.float64)).all(), key
    assert np.isfinite(model.replay_buffer.rewards[:stored]).all()


@pytest.mark.parametrize("cls", [MAHGAC, MAAC])
def test_a_nan_loss_stops_training_with_its_step_and_keeps_the_actor(cls, graph_env, flat_env):
    model = small_model(cls, graph_env if cls is MAHGAC else flat_env)
    model.learn(120)
    actor_before = [p.detach().clone() for p in model.actor.parameters()]
    with th.no_grad():
        next(iter(model.critic.q_head.parameters())).fill_(float("nan"))
    step = model._n_updates + 1
    with pytest.raises(FloatingPointError, match=f"Non-finite critic loss .* at gradient step {step} "):
        model.train(gradient_steps=1, batch_size=16)
    for before, after in zip(actor_before, model.actor.parameters(), strict=True):
        assert th.equal(before, after)


def toy_team_env(**kwargs):
    env = ToyBatchedEnv(num_worlds=2, n_agents=3, n_actions=5, episode_limit=6, **kwargs)
    return make_joint_vec_env(env, n_envs=2, seed=0)


@pytest.mark.parametrize("cls", [MAHGAC, MAAC])
def test_replay_keeps_time_outs_bootstrapping_and_terminations_done(cls):
    """Catches a replay that stores a time-limit truncation as done (the target would not bootstrap)."""
    progress = 5  # column of the toy observation holding t / episode_limit (after the 5 target columns)
    endless = toy_team_env(death_times=[None] * 3)  # nobody dies or wins: every episode times out at 6
    doomed = toy_team_env(death_times=[3] * 3)  # the team dies after 3 steps: every episode terminates
    for env, episode_length in ((endless, 6), (doomed, 3)):
        model = small_model(cls, env, learning_starts=100)
        model.learn(120)
        assert model._n_updates > 0
        buffer = model.replay_buffer
        # Every episode end is recorded as an end; whether it bootstraps is the sample's business.
        assert buffer.dones[: buffer.size()].sum() == model.num_timesteps // episode_length
        data = buffer.sample(512)
        if env is endless:
            time_outs = data.next_observations["obs"][:, 0, progress] == 1.0
            assert time_outs.any() and not time_outs.all()
            assert data.dones[time_outs].sum() == 0, "a time-out was sampled as done"
            assert (data.dones == 0).all()
        else:
            team_died = ~data.next_observations["alive"].bool().any(dim=1)
            assert team_died.any() and not team_died.all()
            np.testing.assert_array_equal(data.dones[:, 0].numpy(), team_died.float().numpy())
        env.close()


@pytest.mark.parametrize("cls", [MAHGAC, MAAC])
def test_polyak_update_moves_the_targets_towards_the_online_networks(cls, graph_env, flat_env):
    """Catches a soft update that pulls the online networks towards the targets instead."""
    env = graph_env if cls is MAHGAC else flat_env
    tau = 0.3

    def model_with_perturbed_targets(target_update_interval: int) -> MAHGAC:
        model = small_model(
            cls, env, learning_starts=1000, tau=tau, target_update_interval=target_update_interval
        )
        model.learn(40)  # fills the replay, no update yet
        generator = th.Generator().manual_seed(1)
        with th.no_grad():  # the targets differ from the online networks, so a mix-up shows
            for target in (model.critic_target, model.actor_target):
                for parameter in target.parameters():
                    parameter.add_(0.1 * th.randn(parameter.shape, generator=generator))
        return model

    def one_step(model: MAHGAC) -> None:
        th.manual_seed(5)
        np.random.seed(5)
        model.train(gradient_steps=1, batch_size=16)

    def snapshot(module: th.nn.Module) -> list[th.Tensor]:
        return [p.detach().clone() for p in module.parameters()]

    model = model_with_perturbed_targets(target_update_interval=1)
    pairs = ((model.critic, model.critic_target), (model.actor, model.actor_target))
    online_before = [snapshot(online) for online, _ in pairs]
    targets_before = [snapshot(target) for _, target in pairs]
    one_step(model)
    # The same step without a target update shows where the optimizer alone takes the online networks.
    reference = model_with_perturbed_targets(target_update_interval=10**6)
    one_step(reference)
    optimizer_only = [snapshot(reference.critic), snapshot(reference.actor)]
    for (online, target), before, old_target, stepped in zip(
        pairs, online_before, targets_before, optimizer_only, strict=True
    ):
        after = snapshot(online)
        for new, old, a in zip(target.parameters(), old_target, after, strict=True):
            th.testing.assert_close(new.detach(), (1 - tau) * old + tau * a)
        assert any(not th.equal(a, b) for a, b in zip(after, before))  # the optimizer moved it
        for a, s in zip(after, stepped, strict=True):
            th.testing.assert_close(a, s)  # and nothing else did


def test_the_rollout_logs_show_a_formation_team_against_its_centre_reference():
    from stable_baselines3.common.logger import KVWriter, Logger

    class Recorder(KVWriter):
        def __init__(self) -> None:
            self.dumps: list[dict] = []

        def write(self, key_values, key_excluded, step=0) -> None:
            self.dumps.append(dict(key_values))

    env = make_joint_vec_env("polygon_formation", n_envs=2, seed=0, env_kwargs=dict(N=3, n_max=3, max_cycles=10))
    model = MAAC("AttentionPolicy", env, learning_starts=1000, batch_size=8, seed=0)
    recorder = Recorder()
    model.set_logger(Logger(folder=None, output_formats=[recorder]))
    model.learn(40, log_interval=1)
    logged = recorder.dumps[-1]
    # Polygon radius 0.5: all on the centre reads 0.5; the random team is elsewhere.
    assert logged["rollout/ep_centre_matched_distance_mean"] == pytest.approx(0.5)
    episodes = list(model.ep_info_buffer)
    assert logged["rollout/ep_mean_matched_distance_mean"] == pytest.approx(
        np.mean([episode["mean_matched_distance"] for episode in episodes])
    )
    assert not any(key.startswith("rollout/ep_is_success") for key in logged)


def test_the_soft_actor_critics_give_their_reward_normalisation_to_the_replay():
    env = make_joint_vec_env("cooperative_navigation", n_envs=2, seed=0, env_kwargs=dict(N=3, n_max=3))
    centred = MAAC("AttentionPolicy", env, gamma=0.9, learning_starts=10, seed=0)  # MAAC's normalisation by default
    assert centred.replay_buffer.reward_scaling and centred.replay_buffer.reward_centering
    assert centred.replay_buffer.discount == 0.9
    scaled_only = MAAC("AttentionPolicy", env, reward_centering=False, seed=0)
    assert scaled_only.replay_buffer.reward_scaling and not scaled_only.replay_buffer.reward_centering
    plain = MAAC("AttentionPolicy", env, reward_scaling=False, seed=0)
    assert not plain.replay_buffer.reward_scaling and not plain.replay_buffer.reward_centering
    # the replay stores only what the networks read
    assert set(plain.replay_buffer.observations) == set(plain.policy.observation_keys)


@pytest.mark.parametrize("algo", ["maac", "mahgac", "g2anet", "maddpg", "dgn"])
def test_training_mode_switches_the_online_networks_and_never_the_targets(algo):
    from sb3_graphmarl import DGN, MADDPG, G2ANet

    classes = {"maac": MAAC, "mahgac": MAHGAC, "g2anet": G2ANet, "maddpg": MADDPG, "dgn": DGN}
    cls = classes[algo]
    env = make_joint_vec_env("cooperative_navigation", n_envs=2, seed=0, env_kwargs=dict(N=3, n_max=3))
    policy = cls(next(iter(cls.policy_aliases)), env, seed=0).policy
    targets = [module for name, module in policy.named_children() if name.endswith("_target")]
    assert policy.online_networks and targets
    for mode in (True, False, True):
        policy.set_training_mode(mode)
        assert policy.training is mode
        assert all(getattr(policy, name).training is mode for name in policy.online_networks)
        assert not any(module.training for target in targets for module in target.modules())
