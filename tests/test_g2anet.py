"""G2ANet: the hard gate and the soft attention against hand computations, the critic, masks,
save/load, seeded determinism, bad input, and a small learning test."""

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

from sb3_graphmarl.adapters import make_joint_vec_env
from sb3_graphmarl.g2anet import G2ANet, G2ANetCritic, G2ANetPolicy
from sb3_graphmarl.mahgac import MAAC
from sb3_graphmarl.mahgac.policies import others_visible
from sb3_graphmarl.nn.g2anet import (
    KEEP,
    G2ANetAttention,
    HardAttention,
    gated_softmax,
    other_agents,
    straight_through_gate,
)
from sb3_graphmarl.nn.graph import masked_softmax

SMALL_POLICY = {
    "features_extractor_kwargs": {"hidden_dim": 32, "features_dim": 32},
    "critic_kwargs": {"hidden_dim": 32, "n_heads": 2, "gate_hidden_dim": 16},
}


def small_model(env, **kwargs) -> G2ANet:
    kwargs.setdefault("policy_kwargs", SMALL_POLICY)
    kwargs.setdefault("batch_size", 32)
    kwargs.setdefault("learning_starts", 50)
    kwargs.setdefault("train_freq", 10)
    kwargs.setdefault("gradient_steps", 1)
    return G2ANet("G2ANetPolicy", env, seed=0, **kwargs)


def to_tensors(obs: dict[str, np.ndarray]) -> dict[str, th.Tensor]:
    return {key: th.as_tensor(value) for key, value in obs.items()}


def forced_gumbels(keep: th.Tensor, strength: float = 1e4) -> th.Tensor:
    """``(B, N, N - 1, 2)`` Gumbel noise that makes the gate keep exactly where ``keep`` (``(B, N, N)``)
    is True, whatever the gate's logits (when they are far smaller than ``strength``)."""
    batch, n_agents = keep.shape[:2]
    others = other_agents(n_agents).expand(batch, n_agents, n_agents - 1)
    sign = 2.0 * th.gather(keep, 2, others).float() - 1.0  # +1 keep, -1 drop
    return strength * th.stack([-sign, sign], dim=-1)


@pytest.fixture(scope="module")
def flat_env():
    env = make_joint_vec_env(
        "cooperative_navigation", n_envs=2, seed=0, env_kwargs={"N": 3, "max_cycles": 20, "graph_obs": False}
    )
    yield env
    env.close()


# ----------------------------------------------------------------------------------------- the gate
def test_other_agents_lists_everyone_but_the_agent_in_order():
    assert other_agents(3).tolist() == [[1, 2], [0, 2], [0, 1]]


@pytest.mark.parametrize("tau", [1.0, 0.5])
def test_straight_through_gate_is_hard_forward_and_relaxed_backward(tau):
    logits = th.tensor([[0.3, 1.2], [0.7, -0.4]], requires_grad=True)  # keep wins, then drop wins
    gumbels = th.tensor([[0.1, -0.2], [0.0, 0.5]])
    gate = straight_through_gate(logits, gumbels, tau)
    assert gate.tolist() == [1.0, 0.0] and KEEP == 1
    gate.sum().backward()
    # d softmax(z / tau)[keep] / dz = p (1 - p) / tau (keep) and -p (1 - p) / tau (drop), p its keep value.
    z = logits.detach() + gumbels
    p = th.sigmoid((z[:, 1] - z[:, 0]) / tau)
    expected = th.stack([-p * (1 - p) / tau, p * (1 - p) / tau], dim=-1)
    th.testing.assert_close(logits.grad, expected)


def test_hard_attention_never_keeps_dead_agents_or_the_agent_itself():
    th.manual_seed(0)
    hard = HardAttention(4, 5, hidden_dim=8)
    queries, keys = th.randn(2, 4, 4), th.randn(2, 4, 5)
    alive = th.tensor([[True, True, False, True], [True, True, True, True]])
    visible = others_visible(alive)
    gate = hard(queries, keys, visible, forced_gumbels(th.ones(2, 4, 4, dtype=th.bool)))  # keep all
    assert gate.tolist() == visible.float().tolist()
    for _ in range(5):  # sampled gates too
        gate = hard(queries, keys, visible)
        assert (gate[~visible] == 0).all() and set(gate.unique().tolist()) <= {0.0, 1.0}


def test_hard_attention_reads_the_pairs_in_order_with_the_bilstm():
    th.manual_seed(0)
    hard = HardAttention(3, 2, hidden_dim=4)
    queries, keys = th.randn(1, 3, 3), th.randn(1, 3, 2)
    alive = th.tensor([[True, False, True]])
    logits = hard.gate_logits(queries, keys, others_visible(alive))
    for i, others in enumerate(other_agents(3).tolist()):
        # Agent i's sequence: [q_i || k_j] over j != i, a dead j's key zeroed.
        sequence = th.stack([th.cat([queries[0, i], keys[0, j] * float(alive[0, j])]) for j in others])
        outputs, _ = hard.lstm(sequence.unsqueeze(0))
        th.testing.assert_close(logits[0, i], hard.gate_head(outputs[0]))


def test_the_gates_gradient_reaches_the_gate_logits():
    th.manual_seed(0)
    attention = G2ANetAttention(4, 4, hidden_dim=8, n_heads=2, gate_hidden_dim=8)
    queries, keys = th.randn(3, 3, 4), th.randn(3, 3, 4)
    visible = others_visible(th.ones(3, 3, dtype=th.bool))
    keep = th.tensor([[0, 0, 1], [0, 0, 0], [1, 1, 0]], dtype=th.bool).expand(3, 3, 3)  # agent 1 keeps no one
    output = attention(queries, keys, visible, forced_gumbels(keep, strength=3.0))  # not saturated
    assert output.gate[0].tolist() == (keep[0] & visible[0]).float().tolist()
    (output.context ** 2).sum().backward()
    for parameter in (attention.hard.gate_head.weight, *attention.hard.lstm.parameters()):
        assert parameter.grad is not None and parameter.grad.isfinite().all() and parameter.grad.abs().sum() > 0


def test_the_gates_gradient_is_the_derivative_of_the_gated_softmax():
    scores = th.tensor([[0.5, -1.0, 2.0]])
    gate = th.tensor([[1.0, 0.0, 1.0]], requires_grad=True)
    mask = th.tensor([[True, True, True]])
    weights = gated_softmax(scores, gate, mask)
    (weights * th.tensor([1.0, 2.0, 3.0])).sum().backward()
    g = gate.detach().clone().requires_grad_(True)
    by_hand = g * scores.exp() / (g * scores.exp()).sum()
    (by_hand * th.tensor([1.0, 2.0, 3.0])).sum().backward()
    th.testing.assert_close(weights, by_hand.detach())
    th.testing.assert_close(gate.grad, g.grad)


# ------------------------------------------------------------------------------- the soft attention
def test_gated_softmax_is_the_masked_softmax_when_everything_is_kept():
    th.manual_seed(0)
    scores, mask = th.randn(4, 5, 5) * 3, th.rand(4, 5, 5) > 0.3
    th.testing.assert_close(gated_softmax(scores, th.ones(4, 5, 5), mask), masked_softmax(scores, mask))


def test_soft_attention_matches_a_loop_over_the_kept_neighbours():
    th.manual_seed(0)
    n_heads, head_dim = 2, 3
    attention = G2ANetAttention(4, 5, hidden_dim=n_heads * head_dim, n_heads=n_heads, gate_hidden_dim=4)
    batch, n_agents = 3, 4
    queries, keys = th.randn(batch, n_agents, 4), th.randn(batch, n_agents, 5)
    alive = th.rand(batch, n_agents) > 0.2
    visible = others_visible(alive)
    keep = th.rand(batch, n_agents, n_agents) > 0.4
    gate = (keep & visible).float()
    context, _ = attention.soft_attention(queries, keys, gate, visible)
    with th.no_grad():
        q, k, v = attention.query(queries), attention.key(keys), attention.value(keys)
        for b in range(batch):
            for i in range(n_agents):
                kept = [j for j in range(n_agents) if gate[b, i, j] == 1]
                expected = th.zeros(n_heads * head_dim)
                for h in range(n_heads):
                    part = slice(h * head_dim, (h + 1) * head_dim)
                    if not kept:
                        continue
                    logits = th.stack([q[b, i, part] @ k[b, j, part] / math.sqrt(head_dim) for j in kept])
                    weights = th.softmax(logits, dim=0)
                    expected[part] = sum(w * v[b, j, part] for w, j in zip(weights, kept))
                th.testing.assert_close(context[b, i], expected)


def test_a_dropped_pair_contributes_nothing_to_the_context():
    th.manual_seed(0)
    attention = G2ANetAttention(4, 4, hidden_dim=8, n_heads=2, gate_hidden_dim=8)
    queries, keys = th.randn(1, 3, 4), th.randn(1, 3, 4)
    visible = others_visible(th.ones(1, 3, dtype=th.bool))
    keep = th.tensor([[[0, 0, 1], [1, 0, 1], [1, 1, 0]]], dtype=th.bool)  # agent 0 drops agent 1
    gumbels = forced_gumbels(keep)
    base = attention(queries, keys, visible, gumbels)
    assert base.gate.tolist() == keep.float().tolist()
    moved = keys.clone()
    moved[0, 1] += 5.0
    output = attention(queries, moved, visible, gumbels)
    th.testing.assert_close(output.context[0, 0], base.context[0, 0])
    assert not th.allclose(output.context[0, 2], base.context[0, 2])  # agent 2 keeps agent 1


# ------------------------------------------------------------------------------------- the critic
def test_critic_depends_on_the_other_agents_actions_not_on_its_own(flat_env):
    model = small_model(flat_env)
    obs = model.policy.prepare_observations(to_tensors(flat_env.reset()))
    actions = th.zeros(2, 3, dtype=th.long)
    own, other = actions.clone(), actions.clone()
    own[:, 0], other[:, 1] = 3, 3
    keep_all = forced_gumbels(th.ones(2, 3, 3, dtype=th.bool))
    critic: G2ANetCritic = model.critic
    original = critic.attention.hard.forward

    def keep_everyone(queries, keys, visible, gumbels=None):
        return original(queries, keys, visible, keep_all)

    critic.attention.hard.forward = keep_everyone  # type: ignore[method-assign]
    with th.no_grad():
        base = critic(obs, actions)
        th.testing.assert_close(critic(obs, own)[:, 0], base[:, 0])
        assert not th.allclose(critic(obs, other)[:, 0], base[:, 0])
        q_values, penalty = critic(obs, actions, return_logit_penalty=True)
    assert q_values.shape == (2, 3, 5) and penalty > 0


def test_critic_logit_penalty_matches_a_hand_computation(flat_env):
    model = small_model(flat_env)
    obs = model.policy.prepare_observations(to_tensors(flat_env.reset()))
    obs["alive"][0, 2] = False
    critic: G2ANetCritic = model.critic
    actions = th.ones(2, 3, dtype=th.long)
    with th.no_grad():
        _, penalty = critic(obs, actions, return_logit_penalty=True)
        states = critic.state_encoder(obs["obs"])
        embeddings = critic.state_action_encoder(
            th.cat([obs["obs"], th.nn.functional.one_hot(actions, 5) * obs["alive"][..., None]], dim=-1)
        )
        _, logits = critic.attention.soft_attention(states, embeddings, th.ones(2, 3, 3), th.ones(2, 3, 3, dtype=th.bool))
    visible = others_visible(obs["alive"]).unsqueeze(1).expand_as(logits)
    expected = 2 * logits[visible].square().mean()  # two heads: MAAC sums over heads
    th.testing.assert_close(penalty, expected)


# --------------------------------------------------------------------------------- the algorithm
def test_masked_actions_are_never_taken():
    # The toy simulator raises on any unavailable action (blocked actions, non-no-ops of dead agents).
    env = make_joint_vec_env(ToyBatchedEnv(num_worlds=2, n_agents=3, n_actions=5, episode_limit=8), n_envs=2, seed=0)
    model = small_model(env, learning_starts=40)
    model.learn(300)
    obs = env.reset()
    for _ in range(20):
        actions, _ = model.predict(obs)
        assert np.take_along_axis(obs["action_mask"].astype(bool), actions[..., None], axis=-1).all()
        obs, *_ = env.step(actions)
    env.close()


def test_save_load_gives_identical_actions(flat_env, tmp_path):
    model = small_model(flat_env, ent_coef="auto")
    model.learn(120)
    model.save(tmp_path / "g2anet.zip")
    loaded = G2ANet.load(tmp_path / "g2anet.zip", env=flat_env)
    assert type(loaded.policy) is G2ANetPolicy
    obs = flat_env.reset()
    np.testing.assert_array_equal(model.predict(obs, deterministic=True)[0], loaded.predict(obs, deterministic=True)[0])
    for name, tensor in model.policy.state_dict().items():
        th.testing.assert_close(loaded.policy.state_dict()[name], tensor)
    loaded.learn(60, reset_num_timesteps=False)


def test_seeded_runs_are_deterministic(flat_env):
    def run() -> list[th.Tensor]:
        model = small_model(flat_env, learning_starts=30)
        model.learn(120)
        return [p.detach().clone() for p in model.policy.parameters()]

    for first, second in zip(run(), run()):
        th.testing.assert_close(first, second, rtol=0, atol=0)


def test_training_moves_the_gate(flat_env):
    model = small_model(flat_env, learning_starts=30)
    before = [p.detach().clone() for p in model.critic.attention.hard.parameters()]
    model.learn(120)
    after = list(model.critic.attention.hard.parameters())
    assert any(not th.equal(b, a) for b, a in zip(before, after))


def test_bad_input_raises_clear_errors(flat_env):
    with pytest.raises(ValueError, match="tau must be positive"):
        small_model(flat_env, policy_kwargs={"critic_kwargs": {"tau": 0.0}})
    with pytest.raises(ValueError, match="divisible by n_heads"):
        small_model(flat_env, policy_kwargs={"critic_kwargs": {"hidden_dim": 30, "n_heads": 4}})
    with pytest.raises(ValueError, match="Policy AttentionPolicy unknown"):
        G2ANet("AttentionPolicy", flat_env)
    with pytest.raises(ValueError, match="same number of actions"):
        G2ANetPolicy(flat_env.observation_space, spaces.MultiDiscrete([5, 5, 4]), lambda _: 1e-3)
    with pytest.raises(ValueError, match="ent_coef"):
        small_model(flat_env, ent_coef="learned")


def test_another_algorithms_file_is_refused(flat_env, tmp_path):
    MAAC("AttentionPolicy", flat_env, seed=0).save(tmp_path / "maac.zip")
    with pytest.raises(ValueError, match="saved by MAAC, not by G2ANet"):
        G2ANet.load(tmp_path / "maac.zip")


# ---------------------------------------------------------------------------------------- learning
@pytest.mark.slow
def test_g2anet_beats_a_random_team_on_cooperative_navigation():
    # Over seeds 0-5 this setting ends at 0.33-0.36 success (sampled actions, 400 episodes) and a mean
    # return of -19.3 to -18.5, against the random team's 0.094 and -25.7.
    th.set_num_threads(1)
    task = easy_navigation(graph_obs=False)
    env = navigation_env(task)
    model = G2ANet(
        "G2ANetPolicy",
        env,
        learning_rate=1e-3,
        buffer_size=20_000,
        learning_starts=400,
        batch_size=128,
        tau=0.01,
        gamma=0.95,
        train_freq=1,
        gradient_steps=1,
        ent_coef=0.05,
        reward_centering=False,  # the setting its seeds were checked with
        policy_kwargs=SMALL_POLICY,
        seed=0,
    )
    model.learn(16_000)
    env.close()
    trained = evaluate(lambda obs: model.predict(obs, deterministic=False)[0], task)
    assert_beats_random(trained, random_team(task), success_gain=0.15, return_gain=4.0)
