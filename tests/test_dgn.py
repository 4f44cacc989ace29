"""DGN: neighbour selection, relation kernel, relation regulariser, the loss against hand computations,
masks, exploration, save/load, determinism, bad input and a small learning test."""

from __future__ import annotations

import math

import graphmarl_envs.mpe  # noqa: F401  (registers the batched MPE tasks)
import numpy as np
import pytest
import torch as th
from _easy_navigation import (
    assert_beats_random,
    easy_navigation,
    evaluate,
    navigation_env,
    random_team,
)
from _toy_envs import ToyBatchedEnv
from gymnasium import spaces

from sb3_graphmarl.adapters import make_joint_vec_env, make_shared_vec_env
from sb3_graphmarl.dgn import DGN, DGNPolicy
from sb3_graphmarl.dgn.dgn import next_step_adjacency
from sb3_graphmarl.mahgac.buffers import JointReplayBufferSamples
from sb3_graphmarl.nn.dgn import RelationKernel, nearest_neighbours, relation_kl
from sb3_graphmarl.nn.graph import masked_softmax

SMALL_POLICY = {"encoder_arch": [32, 32], "n_heads": 2, "head_dim": 8, "n_neighbours": 2}


def small_model(env, **kwargs) -> DGN:
    kwargs.setdefault("policy_kwargs", SMALL_POLICY)
    kwargs.setdefault("batch_size", 32)
    kwargs.setdefault("learning_starts", 50)
    kwargs.setdefault("train_freq", 4)
    return DGN("DGNPolicy", env, seed=0, **kwargs)


def to_tensors(obs: dict[str, np.ndarray]) -> dict[str, th.Tensor]:
    return {key: th.as_tensor(value) for key, value in obs.items()}


@pytest.fixture(scope="module")
def nav_env():
    env = make_joint_vec_env(
        "cooperative_navigation", n_envs=2, seed=0, env_kwargs={"N": 4, "max_cycles": 20, "graph_obs": False}
    )
    yield env
    env.close()


def adjacency_rows(adjacency: th.Tensor) -> list[set[int]]:
    return [set(th.nonzero(row).flatten().tolist()) for row in adjacency]


# ------------------------------------------------------------------------------ neighbourhoods
def test_nearest_neighbours_are_the_k_closest_live_agents_and_the_agent_itself():
    x = th.tensor([0.0, 1.0, 3.0, 3.5, 10.0])
    positions = th.stack([x, th.zeros(5)], dim=-1).unsqueeze(0)  # on a line: distances are |x_i - x_j|
    alive = th.ones(1, 5, dtype=th.bool)
    rows = adjacency_rows(nearest_neighbours(positions, alive, k=3)[0])
    assert rows == [{0, 1, 2}, {0, 1, 2}, {1, 2, 3}, {1, 2, 3}, {2, 3, 4}]

    alive[0, 2] = False  # agent 2 is nobody's neighbour, and its own neighbourhood is itself only
    rows = adjacency_rows(nearest_neighbours(positions, alive, k=3)[0])
    assert rows == [{0, 1, 3}, {0, 1, 3}, {2}, {0, 1, 3}, {1, 3, 4}]

    assert adjacency_rows(nearest_neighbours(positions, alive, k=1)[0]) == [{0}, {1}, {2}, {3}, {4}]
    # k beyond the live agents: every live agent, never a dead one.
    assert adjacency_rows(nearest_neighbours(positions, alive, k=9)[0])[0] == {0, 1, 3, 4}


def test_equidistant_neighbours_go_to_the_lower_index_and_the_agent_comes_first():
    # Agents 1 and 2 are both at distance 1 from agent 0; agent 3 sits on agent 0.
    positions = th.tensor([[[0.0, 0.0], [1.0, 0.0], [-1.0, 0.0], [0.0, 0.0]]])
    alive = th.ones(1, 4, dtype=th.bool)
    rows = adjacency_rows(nearest_neighbours(positions, alive, k=3)[0])
    assert rows[0] == {0, 3, 1}
    assert rows[3] == {3, 0, 1}


def test_the_policy_reads_the_mpe_positions_from_the_observation(nav_env):
    model = small_model(nav_env, policy_kwargs={**SMALL_POLICY, "n_neighbours": 2})
    obs = model.policy.prepare_observations(to_tensors(nav_env.reset()))
    positions = obs["obs"][..., 2:4]  # own velocity, then own position (mpe2's layout)
    adjacency = model.policy.neighbourhood(obs)
    for world in range(2):
        for i in range(4):
            distances = (positions[world] - positions[world, i]).norm(dim=-1)
            distances[i] = -1.0
            assert adjacency_rows(adjacency[world])[i] == set(distances.argsort()[:2].tolist())
    everyone = small_model(nav_env, policy_kwargs={**SMALL_POLICY, "position_slice": None})
    assert everyone.policy.neighbourhood(obs).all()


# ---------------------------------------------------------------------------- relation kernel
def test_relation_kernel_matches_an_explicit_loop():
    th.manual_seed(0)
    batch, n_agents, dim, n_heads, head_dim = 2, 4, 6, 3, 5
    kernel = RelationKernel(dim, 7, n_heads=n_heads, head_dim=head_dim)
    features = th.randn(batch, n_agents, dim)
    adjacency = th.rand(batch, n_agents, n_agents) < 0.5
    adjacency |= th.eye(n_agents, dtype=th.bool)
    output, weights = kernel(features, adjacency)

    query, key, value = kernel.query(features), kernel.key(features), kernel.value(features)
    for b in range(batch):
        for i in range(n_agents):
            neighbours = th.nonzero(adjacency[b, i]).flatten().tolist()
            heads = []
            for m in range(n_heads):
                part = slice(m * head_dim, (m + 1) * head_dim)
                scores = th.stack([query[b, i, part] @ key[b, j, part] / math.sqrt(head_dim) for j in neighbours])
                alpha = th.softmax(scores, dim=0)
                heads.append(sum(alpha[n] * value[b, j, part] for n, j in enumerate(neighbours)))
                expected_weights = th.zeros(n_agents)
                expected_weights[neighbours] = alpha
                th.testing.assert_close(weights[b, m, i], expected_weights)
            th.testing.assert_close(output[b, i], kernel.out(th.cat(heads)))


def test_q_network_reads_the_encoder_and_both_kernels():
    th.manual_seed(0)
    policy = DGNPolicy(
        make_joint_vec_env("cooperative_navigation", env_kwargs={"N": 3, "graph_obs": False}).observation_space,
        spaces.MultiDiscrete([5] * 3),
        lambda _: 1e-3,
        **SMALL_POLICY,
    )
    net = policy.q_net
    obs = th.randn(2, 3, policy.obs_dim)
    adjacency = th.ones(2, 3, 3, dtype=th.bool)
    q_values, attention = net(obs, adjacency)
    h = net.encoder(obs)
    h1, _ = net.kernels[0](h, adjacency)
    h2, second_attention = net.kernels[1](h1, adjacency)
    th.testing.assert_close(q_values, net.q_head(th.cat([h, h1, h2], dim=-1)))
    th.testing.assert_close(attention, second_attention)
    for part in (slice(0, 32), slice(32, 64), slice(64, 96)):  # every level moves the Q-values
        assert net.q_head.weight[:, part].abs().sum() > 0


# ------------------------------------------------------------------------ relation regulariser
def test_relation_kl_is_zero_for_identical_attention_and_matches_the_formula():
    current = th.tensor([[0.5, 0.5, 0.0], [0.2, 0.3, 0.5]])
    assert relation_kl(current, current.clone()).abs().max() < 1e-7
    following = th.tensor([[0.25, 0.75, 0.0], [0.5, 0.25, 0.25]])
    expected = th.tensor(
        [
            0.5 * math.log(0.5 / 0.25) + 0.5 * math.log(0.5 / 0.75),
            0.2 * math.log(0.2 / 0.5) + 0.3 * math.log(0.3 / 0.25) + 0.5 * math.log(0.5 / 0.25),
        ]
    )
    th.testing.assert_close(relation_kl(current, following), expected)
    # KL(G_t || G_t+1), not the reverse
    assert not th.allclose(relation_kl(following, current), expected)


def test_relation_kl_passes_gradient_only_through_the_current_step():
    logits = th.randn(3, 4, requires_grad=True)
    following_logits = th.randn(3, 4, requires_grad=True)
    mask = th.ones(3, 4, dtype=th.bool)
    kl = relation_kl(masked_softmax(logits, mask), masked_softmax(following_logits, mask))
    kl.sum().backward()
    assert logits.grad is not None and logits.grad.abs().sum() > 0
    assert following_logits.grad is None


# ------------------------------------------------------------------------------------- the loss
def transition(model: DGN, env, steps: int = 3) -> JointReplayBufferSamples:
    """A batch of real transitions of ``env`` with random actions and made-up per-agent rewards."""
    rng = np.random.default_rng(0)
    obs = env.reset()
    for _ in range(steps):
        actions = rng.integers(0, 5, size=obs["action_mask"].shape[:2])
        next_obs, *_ = env.step(actions)
    tensors = {key: th.as_tensor(value) for key, value in obs.items() if key in ("obs", "action_mask", "alive")}
    next_tensors = {key: th.as_tensor(value) for key, value in next_obs.items() if key in tensors}
    n_envs, n_agents = actions.shape
    return JointReplayBufferSamples(
        observations=tensors,
        actions=th.as_tensor(actions, dtype=th.long),
        next_observations=next_tensors,
        dones=th.tensor([[0.0], [1.0]])[:n_envs],
        rewards=th.as_tensor(rng.normal(size=(n_envs, n_agents)), dtype=th.float32),
    )


def perturb_target(model: DGN) -> None:
    with th.no_grad():
        for parameter in model.q_net_target.parameters():
            parameter.add_(0.3 * th.randn_like(parameter))


def hand_loss(model: DGN, data: JointReplayBufferSamples, next_graph: str = "current") -> th.Tensor:
    """The loss written out agent by agent: the target net on step t's graph less the agents that left,
    and the KL only where that graph kept the agent's whole neighbourhood."""
    policy = model.policy
    obs = policy.prepare_observations(data.observations)
    next_obs = policy.prepare_observations(data.next_observations)
    adjacency = policy.neighbourhood(obs)
    if next_graph == "current":
        next_adjacency = adjacency.clone()
        for b, j in th.nonzero(~next_obs["alive"]).tolist():
            next_adjacency[b, :, j] = False
            next_adjacency[b, j, j] = True
    else:
        next_adjacency = policy.neighbourhood(next_obs)
    q_values, attention = model.q_net(obs["obs"], adjacency)
    next_q, next_attention = model.q_net_target(next_obs["obs"], next_adjacency)
    batch, n_agents = data.rewards.shape
    td, kl = [], []
    for b in range(batch):
        for i in range(n_agents):
            if not obs["alive"][b, i]:
                continue
            available = next_obs["action_mask"][b, i]
            bootstrap = 0.0 if data.dones[b, 0] or not next_obs["alive"][b, i] else next_q[b, i][available].max()
            target = data.rewards[b, i] + model.gamma * bootstrap
            td.append((q_values[b, i, data.actions[b, i]] - target) ** 2)
            if not next_obs["alive"][b, i] or not th.equal(next_adjacency[b, i], adjacency[b, i]):
                continue
            heads = []
            for m in range(model.policy.n_heads):
                p, q = attention[b, m, i], next_attention[b, m, i]
                support = p > 0
                heads.append((p[support] * (p[support] / q[support]).log()).sum())
            kl.append(th.stack(heads).mean())
    relation = th.stack(kl).mean() if kl else th.zeros(())
    return th.stack(td).mean() + model.relation_coef * relation


def test_loss_matches_a_hand_computation_with_the_target_net_on_the_current_graph(nav_env):
    model = small_model(nav_env, relation_coef=0.5)
    perturb_target(model)
    data = transition(model, nav_env, steps=15)
    loss, diagnostics = model.compute_loss(data)
    th.testing.assert_close(loss, hand_loss(model, data))
    assert diagnostics["relation_loss"] > 0
    # The test can tell: the next step's own graph, or the online net in the target, give other losses.
    assert not th.allclose(loss, hand_loss(model, data, next_graph="next"))
    model.q_net_target.load_state_dict(model.q_net.state_dict())
    assert not th.allclose(loss, model.compute_loss(data)[0])


def test_relation_coef_weights_the_regulariser_only(nav_env):
    model = small_model(nav_env, relation_coef=0.0)
    perturb_target(model)
    data = transition(model, nav_env, steps=5)
    without, diagnostics = model.compute_loss(data)
    model.relation_coef = 2.0
    with_reg, _ = model.compute_loss(data)
    th.testing.assert_close(with_reg - without, th.tensor(2.0 * diagnostics["relation_loss"]))
    th.testing.assert_close(without, th.tensor(diagnostics["td_loss"]))


def test_the_loss_leaves_the_target_network_alone(nav_env):
    model = small_model(nav_env)
    data = transition(model, nav_env)
    loss, _ = model.compute_loss(data)
    loss.backward()
    assert all(parameter.grad is None for parameter in model.q_net_target.parameters())
    assert any(parameter.grad.abs().sum() > 0 for parameter in model.q_net.kernels[1].parameters())


def test_dead_agents_contribute_nothing_and_agents_that_leave_do_not_bootstrap(nav_env):
    model = small_model(nav_env, relation_coef=0.5, policy_kwargs={**SMALL_POLICY, "n_neighbours": 4})
    perturb_target(model)
    data = transition(model, nav_env, steps=4)
    data.dones.zero_()
    obs = data.observations
    obs["alive"][:, 0] = 0
    obs["obs"][:, 0] = 0.0
    obs["action_mask"][:, 0] = 0
    obs["action_mask"][:, 0, 0] = 1
    loss, _ = model.compute_loss(data)
    th.testing.assert_close(loss, hand_loss(model, data))
    data.rewards[:, 0] += 100.0  # the dead agent's reward changes nothing
    th.testing.assert_close(model.compute_loss(data)[0], loss)

    # Agent 1 leaves at t + 1: its target is its reward alone, whatever the next Q-values.
    # Agent 1 leaves at t + 1: it does not bootstrap, the others' targets and graphs go on without it,
    # and no agent's KL compares neighbourhoods of different members.
    data.next_observations["alive"][:, 1] = 0
    leaving, diagnostics = model.compute_loss(data)
    th.testing.assert_close(leaving, hand_loss(model, data))
    assert diagnostics["relation_loss"] == 0.0


def test_next_step_graph_drops_agents_that_left_and_keeps_each_agent():
    adjacency = th.tensor([[[1, 1, 0], [1, 1, 1], [0, 1, 1]]], dtype=th.bool)
    next_alive = th.tensor([[True, False, True]])
    expected = th.tensor([[[1, 0, 0], [1, 1, 1], [0, 0, 1]]], dtype=th.bool)
    assert th.equal(next_step_adjacency(adjacency, next_alive), expected)


# --------------------------------------------------------------------------------- acting, io
def test_masked_actions_are_never_taken():
    # The toy simulator raises on any unavailable action (blocked actions, non-no-ops of dead agents),
    # through the random warm-up, epsilon-greedy collection and the greedy policy alike.
    env = make_joint_vec_env(
        ToyBatchedEnv(num_worlds=2, n_agents=3, n_actions=5, episode_limit=8), n_envs=2, seed=0
    )
    model = small_model(env, learning_starts=40, policy_kwargs={**SMALL_POLICY, "position_slice": None})
    model.learn(300)
    obs = env.reset()
    for deterministic in (True, False) * 10:
        actions, _ = model.predict(obs, deterministic=deterministic)
        mask = obs["action_mask"].astype(bool)
        assert np.take_along_axis(mask, actions[..., None], axis=-1).all()
        obs, *_ = env.step(actions)
    env.close()


def test_epsilon_greedy_explores_at_its_rate_and_anneals(nav_env):
    model = small_model(nav_env, exploration_initial_eps=1.0, exploration_final_eps=0.0, exploration_fraction=0.5)
    obs = nav_env.reset()
    greedy = model.predict(obs, deterministic=True)[0]
    model.exploration_rate = 0.0
    np.testing.assert_array_equal(model.predict(obs)[0], greedy)
    model.exploration_rate = 1.0
    np.random.seed(0)
    draws = np.stack([model.predict(obs)[0] for _ in range(200)])
    assert set(np.unique(draws)) == set(range(5))
    model.learn(200)
    assert model.exploration_rate == pytest.approx(0.0)


def test_save_load_gives_identical_actions(nav_env, tmp_path):
    model = small_model(nav_env)
    model.learn(120)
    model.save(tmp_path / "dgn.zip")
    loaded = DGN.load(tmp_path / "dgn.zip", env=nav_env)
    obs = nav_env.reset()
    np.testing.assert_array_equal(model.predict(obs, deterministic=True)[0], loaded.predict(obs, deterministic=True)[0])
    for name, tensor in model.policy.state_dict().items():
        th.testing.assert_close(loaded.policy.state_dict()[name], tensor)
    assert loaded.policy.n_neighbours == 2 and loaded.relation_coef == model.relation_coef
    loaded.learn(40, reset_num_timesteps=False)


def test_files_of_other_algorithms_are_refused_both_ways(nav_env, tmp_path):
    from sb3_graphmarl.mahgac import MAAC

    MAAC("AttentionPolicy", nav_env, seed=0, batch_size=32, learning_starts=10).save(tmp_path / "maac.zip")
    with pytest.raises(ValueError, match="saved by MAAC, not by DGN: load it with MAAC.load"):
        DGN.load(tmp_path / "maac.zip")
    small_model(nav_env).save(tmp_path / "dgn.zip")
    with pytest.raises(ValueError, match="saved by DGN, not by MAAC"):
        MAAC.load(tmp_path / "dgn.zip")


def test_seeded_runs_are_deterministic(nav_env):
    def run() -> list[th.Tensor]:
        model = small_model(nav_env, learning_starts=30)
        model.learn(120)
        return [parameter.detach().clone() for parameter in model.policy.parameters()]

    for first, second in zip(run(), run()):
        th.testing.assert_close(first, second, rtol=0, atol=0)


def test_polyak_update_moves_the_target_towards_the_online_net(nav_env):
    model = small_model(nav_env, tau=0.25)
    perturb_target(model)
    online = [p.detach().clone() for p in model.q_net.parameters()]
    target = [p.detach().clone() for p in model.q_net_target.parameters()]
    model.policy.soft_update_target(model.tau)
    for before, now, theta in zip(target, model.q_net_target.parameters(), online):
        th.testing.assert_close(now, 0.75 * before + 0.25 * theta)


@pytest.mark.parametrize(
    ("kwargs", "error", "message"),
    [
        ({"relation_coef": -0.1}, ValueError, "relation_coef"),
        ({"exploration_initial_eps": 1.5}, ValueError, "exploration_initial_eps"),
        ({"exploration_fraction": -0.1}, ValueError, "exploration_fraction"),
        ({"max_grad_norm": 0.0}, ValueError, "max_grad_norm"),
        ({"target_update_interval": 0}, ValueError, "target_update_interval"),
        ({"gamma": 1.5}, ValueError, "gamma"),
        ({"policy_kwargs": {"n_neighbours": 0}}, ValueError, "n_neighbours"),
        ({"policy_kwargs": {"position_slice": (2, 99)}}, ValueError, "position_slice"),
    ],
)
def test_bad_hyperparameters_are_refused(nav_env, kwargs, error, message):
    with pytest.raises(error, match=message):
        DGN("DGNPolicy", nav_env, **kwargs)


def test_wrong_spaces_are_refused(nav_env):
    per_agent = make_shared_vec_env("cooperative_navigation", n_envs=1, env_kwargs={"N": 3})
    with pytest.raises(ValueError, match="DGN.*joint multi-agent layout"):
        DGN("DGNPolicy", per_agent)
    per_agent.close()
    with pytest.raises(ValueError, match="lacks the keys"):
        DGNPolicy(spaces.Dict({"obs": spaces.Box(-1, 1, (3, 4), np.float32)}), spaces.MultiDiscrete([5] * 3), lambda _: 1e-3)
    model = small_model(nav_env)
    bigger = make_joint_vec_env("cooperative_navigation", n_envs=2, env_kwargs={"N": 5, "graph_obs": False})
    with pytest.raises(ValueError, match="trained with 4 agents but the env has 5"):
        model.set_env(bigger)
    bigger.close()


# ------------------------------------------------------------------------------------- learning
@pytest.mark.slow
def test_dgn_beats_a_random_team_on_cooperative_navigation():
    # Greedy, 400 test episodes, after 20k team steps: seeds 0-5 end at a mean return of -18.5 to -19.2
    # (seed 5: -21.1) against the random team's -25.7. Their success rates, 0.18-0.29 (seed 5: 0.09), against
    # its 0.094, are not judged: seed 5 learns to approach the landmarks without reaching them.
    th.set_num_threads(1)
    task = easy_navigation()
    env = navigation_env(task)
    model = DGN(
        "DGNPolicy",
        env,
        learning_rate=1e-3,
        buffer_size=20_000,
        learning_starts=400,
        batch_size=128,
        tau=0.05,
        gamma=0.95,
        exploration_fraction=0.3,
        exploration_initial_eps=1.0,
        exploration_final_eps=0.05,
        policy_kwargs={"encoder_arch": [64, 64], "n_heads": 2, "head_dim": 16, "n_neighbours": 3},
        seed=0,
    )
    model.learn(20_000)
    env.close()
    trained = evaluate(lambda obs: model.predict(obs, deterministic=True)[0], task)
    assert_beats_random(trained, random_team(task), success_gain=None, return_gain=3.0)
