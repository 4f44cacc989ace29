"""Value-decomposition algorithm: targets, masks, acting, save/load, seeding, logging and bad input."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3.common.logger import configure
from stable_baselines3.common.vec_env import DummyVecEnv
from test_vd_games import MaskedCoordinationGame, TwoStepGame, joint_spaces, make_vec

from sb3_graphmarl.adapters import make_joint_vec_env
from sb3_graphmarl.common.callbacks import MultiAgentEvalCallback
from sb3_graphmarl.vd.algorithm import (
    G2ACG,
    GACG,
    QMIX,
    ValueDecomposition,
    episode_ends,
    one_step_targets,
    td_lambda_targets,
)
from sb3_graphmarl.vd.policies import GraphPolicy, length_spans
from sb3_graphmarl.vd.presets import preset

SMALL = dict(batch_size=4, learning_starts=0, buffer_size=50, policy_kwargs=dict(hidden_dim=16))


def small_model(cls: type[ValueDecomposition] = QMIX, env=None, **kwargs) -> ValueDecomposition:
    options = {**SMALL, **kwargs}
    options["policy_kwargs"] = {**SMALL["policy_kwargs"], **kwargs.get("policy_kwargs", {})}
    return cls("GraphPolicy", env if env is not None else make_vec(n_envs=2), seed=0, **options)


def parameters_of(model: ValueDecomposition) -> list[np.ndarray]:
    return [p.detach().cpu().numpy().copy() for p in model.policy.parameters()]


def random_batch(batch: int = 3, horizon: int = 5, seed: int = 0) -> tuple[th.Tensor, ...]:
    gen = th.Generator().manual_seed(seed)
    lengths = th.randint(1, horizon + 1, (batch,), generator=gen)
    filled = (th.arange(horizon)[None] < lengths[:, None]).float()
    terminated = th.zeros(batch, horizon)
    terminated[th.arange(batch), lengths - 1] = (th.rand(batch, generator=gen) < 0.5).float()
    rewards = th.randn(batch, horizon, generator=gen) * filled
    next_values = th.randn(batch, horizon, generator=gen)
    return rewards, terminated, filled, next_values


# --------------------------------------------------------------------------------------- targets
def test_td_lambda_zero_equals_the_one_step_target() -> None:
    rewards, terminated, filled, next_values = random_batch()
    expected = one_step_targets(rewards, terminated, next_values, 0.9)
    assert th.equal(td_lambda_targets(rewards, terminated, filled, next_values, 0.9, 0.0), expected)


def test_td_lambda_one_is_the_bootstrapped_monte_carlo_return() -> None:
    rewards, terminated, filled, next_values = random_batch(batch=1, horizon=4)
    filled[:] = 1.0
    terminated[:] = 0.0
    terminated[0, -1] = 1.0
    returns = td_lambda_targets(rewards, terminated, filled, next_values, 0.5, 1.0)
    discounts = 0.5 ** th.arange(4.0)
    assert th.allclose(returns[0, 0], (rewards[0] * discounts).sum())
    terminated[0, -1] = 0.0  # truncated: the last transition bootstraps
    returns = td_lambda_targets(rewards, terminated, filled, next_values, 0.5, 1.0)
    assert th.allclose(returns[0, 0], (rewards[0] * discounts).sum() + 0.5**4 * next_values[0, -1])


def test_truncated_episodes_bootstrap_only_when_asked_and_terminated_never() -> None:
    env = make_vec(n_envs=2, terminate_prob=0.3, episode_limit=4)
    model = small_model(env=env, time_limit_bootstrap=True)
    model.learn(120)
    batch = model.replay_buffer.sample(model.replay_buffer.size())
    lengths = batch.filled.sum(1).long()
    terminated = batch.terminated[th.arange(len(lengths)), lengths - 1]
    assert (terminated == 0).any() and (terminated == 1).any()
    # Truncations happen exactly at the limit; terminations may not.
    assert (lengths[terminated == 0] == 4).all()
    next_values = th.ones_like(batch.rewards)
    targets = model.compute_targets(batch, next_values)
    last = th.arange(len(lengths)), lengths - 1
    expected = batch.rewards[last] + model.gamma * (1 - terminated)
    assert th.allclose(targets[last], expected)
    # Ending a truncation like a termination: no episode's last transition bootstraps.
    ends = episode_ends(batch.filled)
    assert th.equal(ends[last], th.ones(len(lengths))) and ends.sum() == len(lengths)
    inside = (batch.filled - ends).bool()
    ended = batch.terminated.sum(1) == 1
    for td_lambda in (None, 0.6):
        model.td_lambda = td_lambda
        model.time_limit_bootstrap = False
        without = model.compute_targets(batch, next_values)
        model.time_limit_bootstrap = True
        bootstrapped = model.compute_targets(batch, next_values)
        assert th.allclose(without[last], batch.rewards[last])
        assert not th.allclose(without[last], bootstrapped[last])  # the truncated episodes' ends
        assert th.allclose(without[ended], bootstrapped[ended])  # terminated episodes: the same targets
        if td_lambda is None:  # 1-step: only the last transitions differ
            assert th.allclose(without[inside], bootstrapped[inside])
    # The default ends a truncation like a termination, as pymarl does with SMAC's time-outs.
    assert not small_model(env=env).time_limit_bootstrap


# ----------------------------------------------------------------------------------------- masks
def test_batch_masks_stop_at_the_episode_end_and_padding_does_not_change_the_loss() -> None:
    model = small_model(env=make_vec(n_envs=2, terminate_prob=0.4, episode_limit=6))
    model.learn(150)
    batch = model.replay_buffer.sample(8)
    lengths = batch.filled.sum(1).long()
    assert lengths.min() < lengths.max(), "need ragged episodes"
    steps = th.arange(batch.filled.shape[1])[None]
    assert th.equal(batch.filled, (steps < lengths[:, None]).float())
    assert (batch.terminated * (1 - batch.filled)).sum() == 0
    assert (batch.terminated.sum(1) <= 1).all()
    padding = ~(th.arange(batch.obs.shape[1])[None] <= lengths[:, None])
    assert not batch.alive[padding].any()
    th.manual_seed(0)
    loss, _ = model.compute_loss(batch)
    noisy = batch._replace(
        obs=th.where(padding[..., None, None], th.randn_like(batch.obs), batch.obs),
        rewards=th.where(batch.filled.bool(), batch.rewards, th.randn_like(batch.rewards)),
    )
    th.manual_seed(0)
    noisy_loss, _ = model.compute_loss(noisy)
    assert th.allclose(loss, noisy_loss)


@pytest.mark.parametrize("coordination", ["none", "dicg", "gacg", "g2acg"])
def test_skipping_the_padding_keeps_the_valid_q_values_and_their_gradients(coordination: str) -> None:
    """The unroll over spans of the longest episodes equals the padded unroll on every valid step, forward
    and backward (messages included: their gradients reach the coordination module through the spans);
    padded steps get ``q_head(0)``."""
    kwargs = dict(window=2, stochastic_graph=False) if coordination in ("gacg", "g2acg") else {}
    model = small_model(
        env=make_vec(n_envs=2, terminate_prob=0.4, episode_limit=6),
        policy_kwargs=dict(coordination=coordination, coordination_kwargs=kwargs),
    )
    model.learn(150)
    batch = model.replay_buffer.sample(8)
    start = th.full_like(batch.actions[:, :1], -1)
    last_actions = th.cat([start, batch.actions], dim=1)
    n_observations = batch.filled.sum(1).long() + 1
    assert len(set(n_observations.tolist())) > 2  # several spans
    valid = th.arange(batch.obs.shape[1])[None] < n_observations[:, None]
    assert (n_observations[:-1] >= n_observations[1:]).all()  # sampled longest first
    net = model.q_net
    shuffle = th.tensor([3, 0, 6, 1, 7, 2, 5, 4])  # and in another order: gathered, then put back
    results = []
    for lengths, order in ((None, th.arange(8)), (n_observations, th.arange(8)), (n_observations, shuffle)):
        net.zero_grad()
        q_values, _ = net(batch.obs[order], last_actions[order], batch.alive[order], lengths=lengths if lengths is None else lengths[order])
        (q_values[valid[order]] ** 2).sum().backward()
        q_values = q_values[th.argsort(order)]
        # (GACG's released form leaves some of its parameters without gradient)
        grads = {name: th.zeros_like(p) if p.grad is None else p.grad.clone() for name, p in net.named_parameters()}
        results.append((q_values.detach(), grads))
    (padded, padded_grads), *span_results = results
    if coordination != "none":
        assert any(grad.abs().sum() > 0 for name, grad in padded_grads.items() if name.startswith("coordination."))
    for spans, span_grads in span_results:
        assert th.allclose(padded[valid], spans[valid], atol=1e-6)
        for name, padded_grad in padded_grads.items():
            assert th.allclose(padded_grad, span_grads[name], rtol=1e-4, atol=1e-6), name
        with th.no_grad():
            assert th.allclose(spans[~valid], net.q_head(th.zeros(net.hidden_dim)).expand_as(spans[~valid]))


def test_length_spans_cover_each_valid_step_once_over_the_episodes_still_going():
    lengths = [9, 9, 7, 5, 5, 5, 2, 1]
    for n_spans in (1, 2, 3, 8, 20):
        spans = length_spans(lengths, horizon=10, n_spans=n_spans)
        assert len(spans) <= n_spans and spans[0][0] == 0 and spans[-1][1] == 9
        assert all(stop == next_start for (_, stop, _), (next_start, _, _) in zip(spans, spans[1:]))
        assert all(n_live == sum(length > start for length in lengths) for start, _, n_live in spans)
    assert length_spans(lengths, horizon=10, n_spans=1) == [(0, 9, 8)]
    assert length_spans(lengths, horizon=10, n_spans=4) == [(0, 2, 8), (2, 5, 6), (5, 7, 3), (7, 9, 2)]
    with pytest.raises(ValueError, match="sorted longest first"):
        length_spans([1, 3], horizon=5)
    with pytest.raises(ValueError, match="at most|horizon"):
        length_spans([6, 1], horizon=5)


@pytest.mark.parametrize("learning_starts", [0, 10**6])
def test_unavailable_actions_are_never_taken_when_acting_or_warming_up(learning_starts: int) -> None:
    # The game raises on an unavailable action; epsilon stays high so exploration is exercised.
    model = small_model(learning_starts=learning_starts, exploration_anneal_steps=10**6)
    model.learn(400)
    assert model.replay_buffer.size() > 20
    for episode in model.replay_buffer.episodes:
        taken = np.take_along_axis(episode.action_mask[:-1], episode.actions[..., None].astype(np.int64), -1)
        assert taken.all()


@pytest.mark.parametrize("double_q", [True, False])
def test_targets_maximise_over_available_actions_only(double_q: bool) -> None:
    model = small_model(double_q=double_q)
    online = th.tensor([[[[1.0, 9.0, 2.0]]]])
    target = th.tensor([[[[3.0, 100.0, 5.0]]]])
    mask = th.tensor([[[[True, False, True]]]])
    value = model._next_agent_values(online, target, mask)
    assert value.item() == 5.0


def test_double_q_takes_the_target_value_at_the_online_argmax_among_available_actions() -> None:
    """Catches a double-Q target that takes its argmax from the target net, or ignores the mask."""
    model = small_model(double_q=True)
    # Two agents. Action 1 is unavailable to both and the best for both nets; among the rest the online
    # net prefers another action than the target net does.
    online = th.tensor([[[[4.0, 9.0, 2.0], [0.0, 50.0, 1.0]]]])
    target = th.tensor([[[[3.0, 100.0, 5.0], [-2.0, 70.0, -6.0]]]])
    mask = th.tensor([[[[True, False, True], [True, False, True]]]])
    value = model._next_agent_values(online, target, mask)
    # Online argmax among {0, 2}: agent 0 -> 0, agent 1 -> 2; their target values are 3 and -6.
    assert value.tolist() == [[[3.0, -6.0]]]
    model.double_q = False  # the target net's own masked max: 5 and -2
    assert model._next_agent_values(online, target, mask).tolist() == [[[5.0, -2.0]]]


def test_greedy_predict_respects_masks() -> None:
    model = small_model()
    obs = make_vec(n_envs=2).reset()
    with th.no_grad():
        for param in model.policy.q_net.q_head.parameters():
            param.zero_()
        model.policy.q_net.q_head.bias[:] = th.arange(4.0)  # prefers the highest index
    actions, _ = model.predict(obs, deterministic=True)
    expected = np.where(obs["action_mask"], np.arange(4), -1).argmax(-1)
    assert np.array_equal(actions, expected)


@th.no_grad()
def hand_one_step_targets(model: ValueDecomposition, batch) -> th.Tensor:
    """``r_t + gamma (1 - d_t) Q_tot'(s_{t+1}, argmax_a Q(o_{t+1}, a))`` step by step, the argmax over the
    available actions, with ``d_t`` 1 at a terminating transition only (time-limit truncations bootstrap)."""
    start = th.full_like(batch.actions[:, :1], -1)
    last_actions = th.cat([start, batch.actions], dim=1)
    online, _ = model.q_net(batch.obs, last_actions, batch.alive)
    target, _ = model.q_net_target(batch.obs, last_actions, batch.alive)
    targets = th.zeros_like(batch.rewards)
    for b in range(len(batch.rewards)):
        for t in range(int(batch.filled[b].sum())):
            available = batch.action_mask[b, t + 1]
            best = th.where(available, online[b, t + 1], -th.inf).argmax(-1)
            agent_values = target[b, t + 1, th.arange(len(best)), best]
            q_tot_next = model.mixer_target(agent_values, batch.state[b, t + 1]).item()
            bootstrap = 1.0 - batch.terminated[b, t].item()
            targets[b, t] = batch.rewards[b, t] + model.gamma * bootstrap * q_tot_next
    return targets


@pytest.mark.parametrize("td_loss_coef", [1.0, 0.5])
def test_td_loss_and_its_gradient_equal_a_hand_computation_with_each_step_mixed_on_its_own(td_loss_coef) -> None:
    """The loss mixes only the existing transitions: catches a state of the wrong step in the online
    ``Q_tot`` (e.g. ``s_{t+1}``), an unmasked or wrongly normalised mean and a mixer that sees padding."""
    model = small_model(
        env=make_vec(n_envs=2, terminate_prob=0.3, episode_limit=5), gamma=0.9, learning_rate=1e-2,
        target_update_interval=10**6, td_loss_coef=td_loss_coef,
    )
    model.learn(120)
    batch = model.replay_buffer.sample(8)
    assert batch.filled.sum(1).min() < batch.filled.shape[1], "need padding"
    targets = hand_one_step_targets(model, batch)
    start = th.full_like(batch.actions[:, :1], -1)
    online, _ = model.q_net(batch.obs, th.cat([start, batch.actions], dim=1), batch.alive)
    squared_errors = []
    for b in range(len(batch.rewards)):
        for t in range(int(batch.filled[b].sum())):
            chosen = online[b, t].gather(-1, batch.actions[b, t].unsqueeze(-1)).squeeze(-1)
            q_total = model.mixer(chosen, batch.state[b, t]).squeeze(-1)
            squared_errors.append((q_total - targets[b, t]) ** 2)
    expected = td_loss_coef * th.stack(squared_errors).mean()
    model.policy.optimizer.zero_grad()
    expected.backward()
    expected_grads = [parameter.grad.clone() for parameter in model.policy.online_parameters()]
    model.policy.optimizer.zero_grad()
    loss, diagnostics = model.compute_loss(batch)
    loss.backward()
    assert diagnostics["td_loss"] == pytest.approx(expected.item(), rel=1e-5)
    for expected_grad, parameter in zip(expected_grads, model.policy.online_parameters()):
        assert th.allclose(parameter.grad, expected_grad, rtol=1e-4, atol=1e-7)


@pytest.mark.parametrize("game", ["two_step", "truncated"])
def test_loss_targets_bootstrap_from_the_next_state(game: str, monkeypatch) -> None:
    """Catches targets built from ``Q_tot'(s_t)`` instead of ``Q_tot'(s_{t+1})``."""
    if game == "two_step":  # every episode is two steps long and terminates
        env, kwargs = make_vec(TwoStepGame, n_envs=2), {}
    else:  # ragged episodes, some cut by the time limit, which then bootstraps
        env = make_vec(n_envs=2, terminate_prob=0.3, episode_limit=4)
        kwargs = dict(time_limit_bootstrap=True)
    model = small_model(env=env, gamma=0.9, learning_rate=1e-2, target_update_interval=10**6, **kwargs)
    model.learn(120)
    assert model._n_updates > 0
    # Online and target nets differ, so a target computed with the wrong net is caught too.
    assert not th.equal(model.q_net.q_head.weight, model.q_net_target.q_head.weight)
    batch = model.replay_buffer.sample(8)
    lengths = batch.filled.sum(1).long()
    if game == "two_step":
        assert (lengths == 2).all() and (batch.terminated[:, 1] == 1).all()
    else:
        assert (batch.terminated.sum(1) == 0).any() and (batch.terminated.sum(1) == 1).any()
    captured = []
    compute_targets = model.compute_targets

    def recording_compute_targets(*args):
        captured.append(compute_targets(*args))
        return captured[-1]

    monkeypatch.setattr(model, "compute_targets", recording_compute_targets)
    model.compute_loss(batch)
    filled = batch.filled.bool()
    th.testing.assert_close(captured[0][filled], hand_one_step_targets(model, batch)[filled])


@pytest.mark.parametrize("coordination", ["none", "dicg", "gacg", "g2acg"])
def test_graph_modules_read_the_agent_input_and_qmix_gets_none_built(coordination: str) -> None:
    """DICG/GACG/G2ACG read ``[obs, last action, id]`` as the released code; QMIX's module reads nothing."""
    net = small_model(policy_kwargs=dict(coordination=coordination)).q_net
    assert net.coordination_reads_agent_input == (coordination != "none")
    assert net.coordination_dim == (net.obs_dim if coordination == "none" else net.base_input_dim)


@pytest.mark.parametrize("coordination", ["gacg", "g2acg"])
def test_the_group_divider_reads_the_raw_observations_as_the_released_code(coordination: str) -> None:
    """GACG's divider windows the observations alone; the agent input's last action and id are not in it."""
    model = small_model(policy_kwargs=dict(coordination=coordination, coordination_kwargs=dict(window=2)))
    net = model.q_net
    assert net.coordination_dim == net.base_input_dim > net.obs_dim
    for module in (net.coordination, model.q_net_target.coordination):
        assert module.divider_input_dim == net.obs_dim
        assert module.group_divider.hidden.in_features == 2 * net.obs_dim
    chosen = small_model(policy_kwargs=dict(
        coordination=coordination, coordination_kwargs=dict(window=2, divider_input_dim=net.base_input_dim)
    ))
    assert chosen.q_net.coordination.divider_input_dim == net.base_input_dim  # an explicit width wins


@pytest.mark.parametrize("coordination", ["none", "dicg", "gacg", "g2acg"])
def test_the_target_pass_given_the_online_pass_gives_the_target_networks_own_q_values(coordination: str) -> None:
    """The target network reads the online pass's ``reusable`` parts (e.g. a frozen divider's groups) and
    gets its own Q-values all the same, after the two networks' trained parameters have drifted apart."""
    kwargs = dict(window=2) if coordination in ("gacg", "g2acg") else {}
    model = small_model(policy_kwargs=dict(coordination=coordination, coordination_kwargs=kwargs))
    model.learn(60)
    with th.no_grad():
        for param in model.q_net.parameters():
            if param.requires_grad:
                param.add_(0.3 * th.randn_like(param))
    batch = model.replay_buffer.sample(4)
    last_actions = th.cat([th.full_like(batch.actions[:, :1], -1), batch.actions], dim=1)
    lengths = batch.filled.sum(1).long() + 1
    _, online = model.q_net(batch.obs, last_actions, batch.alive, lengths=lengths)
    with th.no_grad():
        th.manual_seed(3)
        reused, output = model.q_net_target(batch.obs, last_actions, batch.alive, lengths=lengths, reuse=online)
        th.manual_seed(3)
        own, _ = model.q_net_target(batch.obs, last_actions, batch.alive, lengths=lengths)
    th.testing.assert_close(reused, own, rtol=0, atol=0)
    assert output.stats == {} and float(output.aux_loss) == 0.0  # a target pass computes messages alone


@pytest.mark.parametrize("last_action, agent_id", [(True, True), (True, False), (False, True)])
def test_the_agent_input_layer_reads_the_inputs_and_the_messages_concatenated(last_action, agent_id) -> None:
    """The input layer, applied part by part (with or without the base inputs built), is
    ``input_layer([obs, last action one-hot, id one-hot, message])``, no previous action (-1) reading zeros:
    a slip in a column offset, the action table's padding row or the id columns would show here."""
    kwargs = dict(coordination_kwargs=dict(window=2), obs_last_action=last_action, obs_agent_id=agent_id)
    net = small_model(G2ACG, policy_kwargs=kwargs).q_net
    gen = th.Generator().manual_seed(0)
    obs = th.randn(2, 3, net.n_agents, net.obs_dim, generator=gen)
    last_actions = th.randint(-1, net.n_actions, (2, 3, net.n_agents), generator=gen)
    last_actions[0, 0] = -1
    messages = th.randn(2, 3, net.n_agents, net.coordination.message_dim, generator=gen)
    with th.no_grad():
        net.input_layer.weight.normal_(generator=gen)  # no column may pass for another by being small
    base = net.base_inputs(obs, last_actions)
    expected = th.relu(net.input_layer(th.cat([base, messages], dim=-1)))
    th.testing.assert_close(net._input_features(obs, last_actions, messages, None), expected)
    th.testing.assert_close(net._input_features(obs, last_actions, messages, base), expected)


# ------------------------------------------------------------------------------- recurrent acting
@pytest.mark.parametrize("coordination", ["none", "dicg", "gacg"])
def test_step_by_step_q_values_match_the_training_unroll(coordination: str) -> None:
    kwargs = dict(window=2, stochastic_graph=False) if coordination == "gacg" else {}
    model = small_model(policy_kwargs=dict(coordination=coordination, coordination_kwargs=kwargs))
    model.learn(60)
    episode = max(model.replay_buffer.episodes, key=lambda e: e.length)
    policy = model.policy
    policy.set_training_mode(False)
    state = policy.initial_state(1)
    stepwise = []
    with th.no_grad():
        for t in range(episode.length + 1):
            obs, alive = th.as_tensor(episode.obs[t : t + 1]).float(), th.as_tensor(episode.alive[t : t + 1]).bool()
            q_values, state = policy.step_q_values(obs, alive, state)
            stepwise.append(q_values[0])
            if t < episode.length:
                state = state._replace(last_action=th.as_tensor(episode.actions[t : t + 1].astype(np.int64)))
        last_actions = th.as_tensor(
            np.concatenate([-np.ones((1, episode.obs.shape[1])), episode.actions]), dtype=th.long
        )
        unrolled, _ = policy.q_net(
            th.as_tensor(episode.obs)[None], last_actions[None], th.as_tensor(episode.alive)[None]
        )
    assert th.allclose(th.stack(stepwise), unrolled[0], atol=1e-5)


def test_predict_follows_the_recurrent_convention() -> None:
    model = small_model()
    env = make_vec(n_envs=2)
    obs = env.reset()
    actions, state = model.predict(obs, deterministic=True)
    assert actions.shape == (2, 3) and state.hidden.shape == (2, 3, 16)
    assert np.array_equal(state.last_action, actions)
    obs, _, _, _ = env.step(actions)
    _, state_after = model.predict(
        obs, state=state, episode_start=np.array([False, False]), deterministic=True
    )
    fresh, _ = model.predict(obs, state=state, episode_start=np.array([True, True]), deterministic=True)
    assert np.array_equal(fresh, model.predict(obs, deterministic=True)[0])
    assert not np.allclose(state_after.hidden, model.predict(obs, deterministic=True)[1].hidden)
    single, _ = model.predict({k: v[0] for k, v in obs.items()}, deterministic=True)
    assert single.shape == (3,) and np.array_equal(single, fresh[0])
    assert all(isinstance(part, np.ndarray) for part in state)  # SB3's contract: numpy in and out


def test_collection_keeps_the_recurrent_state_as_tensors_and_resets_only_starting_rows() -> None:
    model = small_model(env=make_vec(n_envs=2))
    model.learn(30)
    state = model._rollout_state
    assert state is not None and all(isinstance(part, th.Tensor) for part in state)
    assert {part.device for part in state} == {model.policy.device}
    # The next action's input is the action taken (exploration included), as the env was given it.
    actions, _ = model._sample_action(learning_starts=0)
    assert np.array_equal(model._rollout_state.last_action.cpu().numpy(), actions)
    policy = model.policy
    reset = policy.start_episodes(model._rollout_state, np.array([True, False]), n_envs=2)
    fresh = policy.initial_state(1)
    for part, kept, fresh_part in zip(reset, model._rollout_state, fresh, strict=True):
        assert th.equal(part[0], fresh_part[0]) and th.equal(part[1], kept[1])


# -------------------------------------------------------------------------------- save and load
@pytest.mark.parametrize("cls", [QMIX, G2ACG])
def test_save_load_gives_identical_actions_and_q_values(cls: type[ValueDecomposition], tmp_path) -> None:
    env = make_vec(n_envs=2)
    model = small_model(cls, env=env, td_lambda=0.5, learning_rate=1e-3)
    model.learn(80)
    obs = env.reset()
    actions, state = model.predict(obs, deterministic=True)
    model.save(tmp_path / "model.zip")
    loaded = cls.load(tmp_path / "model.zip", env=env)
    loaded_actions, loaded_state = loaded.predict(obs, deterministic=True)
    assert np.array_equal(actions, loaded_actions)
    assert np.array_equal(state.hidden, loaded_state.hidden)
    for a, b in zip(parameters_of(model), parameters_of(loaded), strict=True):
        assert np.array_equal(a, b)
    assert loaded.td_lambda == 0.5 and loaded.policy.coordination == cls.default_coordination
    assert type(loaded.policy.optimizer) is type(model.policy.optimizer)
    model.policy.save(tmp_path / "policy.pth")
    policy = GraphPolicy.load(tmp_path / "policy.pth")
    assert np.array_equal(policy.predict(obs, deterministic=True)[0], actions)
    loaded.learn(40, reset_num_timesteps=False)


def test_replay_buffer_round_trip(tmp_path) -> None:
    model = small_model()
    model.learn(100)
    model.save_replay_buffer(tmp_path / "buffer.pkl")
    other = small_model()
    other.load_replay_buffer(tmp_path / "buffer.pkl")
    assert other.replay_buffer.size() == model.replay_buffer.size()
    assert np.array_equal(other.replay_buffer.episodes[-1].obs, model.replay_buffer.episodes[-1].obs)
    other.train(gradient_steps=1, batch_size=4)
    bigger_team = small_model(env=make_vec(n_agents=4))
    wrong_team_size = r"does not fit this model \(observation 'action_mask' of shape \(3, 4\) in the buffer, \(4, 4\)"
    with pytest.raises(ValueError, match=wrong_team_size):
        bigger_team.load_replay_buffer(tmp_path / "buffer.pkl")


@pytest.mark.parametrize("coordination", ["none", "dicg", "gacg", "g2acg"])
def test_seeded_runs_are_bit_identical(coordination: str) -> None:
    runs = []
    for _ in range(2):
        model = small_model(policy_kwargs=dict(coordination=coordination))
        model.learn(100)
        runs.append(parameters_of(model))
    for a, b in zip(*runs, strict=True):
        assert np.array_equal(a, b)


# ------------------------------------------------------------------------------- configuration
def test_presets_configure_optimizer_targets_and_batch() -> None:
    pymarl2 = small_model(**preset("pymarl2", batch_size=4, policy_kwargs=dict(hidden_dim=16)))
    assert isinstance(pymarl2.policy.optimizer, th.optim.Adam) and pymarl2.td_lambda == 0.6
    assert pymarl2.learning_rate == 1e-3 and pymarl2.exploration_anneal_steps == 100_000
    gacg = small_model(**preset("gacg_repo", batch_size=4, policy_kwargs=dict(hidden_dim=16)))
    assert isinstance(gacg.policy.optimizer, th.optim.RMSprop) and gacg.td_lambda is None
    assert gacg.policy.optimizer.defaults["alpha"] == 0.99 and gacg.policy.optimizer.defaults["eps"] == 1e-5
    assert preset("gacg_repo", policy_kwargs=dict(coordination="gacg"))["policy_kwargs"]["mixer"] == "qmix"
    # Both references end an episode at SMAC's time limit like a termination; pymarl2 halves its loss.
    assert not pymarl2.time_limit_bootstrap and not gacg.time_limit_bootstrap
    assert pymarl2.td_loss_coef == 0.5 and gacg.td_loss_coef == 1.0


def test_td_loss_coef_scales_the_td_loss_and_nothing_else() -> None:
    model = small_model()
    model.learn(100)
    batch = model.replay_buffer.sample(4)
    loss, diagnostics = model.compute_loss(batch)
    model.td_loss_coef = 0.5
    half, half_diagnostics = model.compute_loss(batch)
    assert half.item() == pytest.approx(0.5 * loss.item())
    assert half_diagnostics["td_loss"] == pytest.approx(0.5 * diagnostics["td_loss"])
    assert half_diagnostics["td_error_abs"] == pytest.approx(diagnostics["td_error_abs"])


def test_td_loss_coef_leaves_the_coordination_loss_unscaled() -> None:
    model = small_model(GACG, policy_kwargs=dict(coordination_kwargs=dict(mode="paper", group_loss_weight=1.0, window=2)))
    model.learn(100)
    batch = model.replay_buffer.sample(4)
    th.manual_seed(0)
    loss, diagnostics = model.compute_loss(batch)
    assert diagnostics["aux_loss"] != 0.0
    model.td_loss_coef = 0.5
    th.manual_seed(0)  # the same edge samples
    half, half_diagnostics = model.compute_loss(batch)
    assert half_diagnostics["aux_loss"] == pytest.approx(diagnostics["aux_loss"])
    assert half.item() == pytest.approx(0.5 * diagnostics["td_loss"] + diagnostics["aux_loss"])


def test_policy_kwargs_choose_the_coordination_module_and_mixer() -> None:
    model = small_model(
        GACG, policy_kwargs=dict(coordination="g2acg", coordination_kwargs=dict(heads=2), mixer="vdn")
    )
    assert type(model.policy.q_net.coordination).__name__ == "G2ACGModule"
    assert type(model.policy.mixer).__name__ == "VDNMixer"
    assert type(small_model(GACG).policy.q_net.coordination).__name__ == "GACGModule"


def test_epsilon_anneals_linearly_in_env_steps() -> None:
    model = small_model(exploration_anneal_steps=100, exploration_final_eps=0.1)
    model.learn(50)
    assert model.exploration_rate == pytest.approx(1.0 - 0.9 * model.num_timesteps / 100)
    model.learn(100, reset_num_timesteps=False)
    assert model.exploration_rate == pytest.approx(0.1)


def test_hard_targets_update_every_k_episodes_and_soft_targets_every_step() -> None:
    model = small_model(target_update_interval=10**6)
    model.learn(150)
    online = model.policy.q_net.q_head.weight
    assert model._n_updates > 0 and not th.equal(online, model.policy.q_net_target.q_head.weight)
    model.target_update_interval = 1
    model.train(gradient_steps=1, batch_size=4)
    assert th.equal(online, model.policy.q_net_target.q_head.weight)
    soft = small_model(tau=0.5)
    before = soft.policy.q_net_target.q_head.weight.clone()
    soft.learn(60)
    after = soft.policy.q_net_target.q_head.weight
    assert not th.equal(before, after) and not th.equal(after, soft.policy.q_net.q_head.weight)


def test_one_update_round_per_train_freq_episodes() -> None:
    model = small_model(train_freq_episodes=3, gradient_steps=2)
    model.learn(200)
    stored = model.replay_buffer.n_episodes_added
    assert model._n_updates > 0
    # Updates start once batch_size episodes are stored; then two steps per three finished episodes.
    assert model._n_updates <= 2 * (stored // 3) and model._n_updates >= 2 * ((stored - 4) // 3) - 2


# ------------------------------------------------------------------------------ logging and eval
def test_logger_records_returns_win_rate_epsilon_losses_and_graph_stats(tmp_path) -> None:
    model = small_model(policy_kwargs=dict(coordination="dicg"))
    model.set_logger(configure(str(tmp_path), ["csv"]))
    model.learn(200, log_interval=5)
    header = (tmp_path / "progress.csv").read_text().splitlines()[0].split(",")
    for key in [
        "rollout/ep_rew_mean",
        "rollout/win_rate",
        "rollout/exploration_rate",
        "train/loss",
        "train/grad_norm",
        "train/q_taken_mean",
        "train/target_mean",
        "graph/attention_entropy",
    ]:
        assert key in header


def test_eval_callback_writes_evaluations_npz_with_wins_as_successes(tmp_path) -> None:
    model = small_model()
    # The game reports only battle_won: the adapter's team info adds the is_success the callback records.
    eval_env = make_joint_vec_env(MaskedCoordinationGame, n_envs=2, monitor=False)
    callback = MultiAgentEvalCallback(
        eval_env, n_eval_episodes=4, eval_freq=20, log_path=str(tmp_path), verbose=0
    )
    model.learn(100, callback=callback, progress_bar=True)
    data = np.load(tmp_path / "evaluations.npz")
    assert set(data.files) >= {"timesteps", "results", "ep_lengths", "successes"}
    assert data["results"].shape[1] == 4 and data["successes"].shape == data["results"].shape
    assert data["timesteps"][0] == 40


# ------------------------------------------------------------------------------------ bad input
def test_env_without_the_joint_layout_is_rejected_with_the_adapter_to_use() -> None:
    with pytest.raises(ValueError, match="make_joint_vec_env"):
        QMIX("GraphPolicy", DummyVecEnv([lambda: gym.make("CartPole-v1")]))


def test_box_actions_are_rejected() -> None:
    class BoxGame(TwoStepGame):
        def __init__(self) -> None:
            super().__init__()
            self.action_space = spaces.Box(-1, 1, (2, 3))

    with pytest.raises(ValueError, match="Continuous"):
        QMIX("GraphPolicy", DummyVecEnv([BoxGame]))


def test_loading_with_a_different_agent_count_fails_clearly(tmp_path) -> None:
    model = small_model()
    model.save(tmp_path / "model.zip")
    with pytest.raises(ValueError, match="trained with 3 agents but the env has 4"):
        QMIX.load(tmp_path / "model.zip", env=make_vec(n_agents=4))
    with pytest.raises(ValueError, match="3 agents"):
        model.set_env(make_vec(n_agents=4))
    with pytest.raises(ValueError, match="built for 3 agents"):
        model.predict(make_vec(n_agents=4).reset())


def test_nan_observations_are_rejected() -> None:
    class NaNGame(MaskedCoordinationGame):
        def _obs(self) -> dict[str, np.ndarray]:
            obs = super()._obs()
            if self.t == 2:
                obs["obs"][0, 0] = np.nan
            return obs

    model = small_model(env=DummyVecEnv([NaNGame]), learning_starts=10**6)
    with pytest.raises(ValueError, match="NaN"):
        model.learn(50)


def test_a_nan_loss_stops_training_with_its_step_and_leaves_the_parameters_intact() -> None:
    model = small_model()
    model.learn(100)
    before = parameters_of(model)
    with th.no_grad():
        model.policy.mixer.value[-1].bias.fill_(float("nan"))
    before[[n for n, _ in model.policy.named_parameters()].index("mixer.value.2.bias")][:] = np.nan
    with pytest.raises(
        FloatingPointError, match=f"gradient step {model._n_updates + 1} \\(env step {model.num_timesteps}\\)"
    ):
        model.train(gradient_steps=1, batch_size=4)
    for a, b in zip(before, parameters_of(model), strict=True):
        assert np.array_equal(a, b, equal_nan=True)


def test_bad_hyperparameters_fail_at_construction() -> None:
    with pytest.raises(ValueError, match="td_lambda"):
        small_model(td_lambda=1.5)
    with pytest.raises(ValueError, match="coordination module"):
        small_model(policy_kwargs=dict(coordination="gcn"))
    with pytest.raises(TypeError, match="do not fit G2ACGModule.*n_layers"):
        small_model(G2ACG, policy_kwargs=dict(coordination_kwargs=dict(layers=2)))
    with pytest.raises(ValueError, match="mixer"):
        small_model(policy_kwargs=dict(mixer="qtran"))
    with pytest.raises(ValueError, match="Cannot sample 64 episodes"):
        small_model().train(gradient_steps=1, batch_size=64)


def test_policy_alias_and_joint_spaces() -> None:
    assert QMIX.policy_aliases["GraphPolicy"] is GraphPolicy
    observation_space, action_space = joint_spaces(2, 3, 4, 5)
    policy = GraphPolicy(observation_space, action_space, lambda _: 1e-3)
    assert policy.q_net.input_layer.in_features == 3 + 5 + 2
