import dataclasses

import pytest
import torch as th

from sb3_graphmarl.nn.base import CoordinationOutput, NoCoordination
from sb3_graphmarl.nn.coordination import (
    COORDINATION_MODULES,
    DICGModule,
    G2ACGModule,
    GACGModule,
    make_coordination_module,
)
from sb3_graphmarl.nn.graph import gcn_normalize
from sb3_graphmarl.nn.group_graph import (
    GroupDivider,
    cholesky_factor,
    full_window,
    gaussian_edges,
    group_covariance,
    group_distance_ratio,
)

B, T, N, D = 3, 14, 5, 12
WINDOW = 4

CONFIGS = {
    "dicg": ("dicg", {}),
    "gacg-official": ("gacg", {"mode": "official", "window": WINDOW}),
    "gacg-paper": ("gacg", {"mode": "paper", "window": WINDOW}),
    "g2acg-official": ("g2acg", {"mode": "official", "window": WINDOW, "heads": 2, "message_coef": 0.5}),
    "g2acg-paper": ("g2acg", {"mode": "paper", "window": WINDOW, "weight_by_edges": True}),
}


def make(config, **extra):
    name, kwargs = CONFIGS[config]
    return make_coordination_module(name, D, N, **{**kwargs, **extra})


def episode_batch(seed=0):
    gen = th.Generator().manual_seed(seed)
    death = th.randint(T // 2, 2 * T, (B, 1, N), generator=gen)
    alive = th.arange(T)[None, :, None] < death
    obs = th.randn(B, T, N, D, generator=gen) * alive[..., None]
    return obs, alive


def test_registry_builds_every_module_by_name():
    assert set(COORDINATION_MODULES) == {"none", "dicg", "gacg", "g2acg"}
    assert COORDINATION_MODULES["none"] is NoCoordination
    obs, alive = episode_batch()
    for name, cls in COORDINATION_MODULES.items():
        module = cls(D, N)
        out = module(obs, alive)
        assert isinstance(out, CoordinationOutput)
        assert out.messages.shape == (B, T, N, module.message_dim)
        assert out.aux_loss.shape == ()
    with pytest.raises(ValueError, match="unknown coordination module"):
        make_coordination_module("qmix", D, N)


@pytest.mark.parametrize("config", CONFIGS)
def test_bad_input_raises(config):
    module = make(config)
    obs, alive = episode_batch()
    with pytest.raises(ValueError, match="obs of shape"):
        module(obs[..., 1:], alive)
    with pytest.raises(ValueError, match="alive must have shape"):
        module(obs, alive[:, :-1])


def test_bad_options_raise():
    with pytest.raises(ValueError, match="unknown GACG mode"):
        GACGModule(D, N, mode="faithful")
    with pytest.raises(ValueError, match="message_coef must be positive"):
        G2ACGModule(D, N, message_coef=0.0)


def test_the_message_keeps_one_dimension_per_head_on_small_observations():
    # The paper's best setting (8 heads, coefficient 0.5) on an observation too short for 8 * k dims.
    assert int(0.5 * D) < 8
    assert G2ACGModule(D, N, heads=8, message_coef=0.5).message_dim == 8
    assert G2ACGModule(40, N, heads=8, message_coef=0.5).message_dim == 16  # 20 rounded down to 8 * 2
    default = G2ACGModule(40, N)  # the defaults are that setting, with 2 layers
    assert (default.heads, default.message_dim, len(default.convs)) == (8, 16, 2)


def test_divider_reads_only_the_leading_features():
    th.manual_seed(0)
    module = GACGModule(D, N, window=WINDOW, divider_input_dim=D - 4)
    assert module.group_divider.hidden.in_features == WINDOW * (D - 4)
    obs, alive = episode_batch()
    changed = obs.clone()
    changed[..., D - 4 :] = th.randn_like(changed[..., D - 4 :])
    assert th.equal(module.divide_groups(obs, alive), module.divide_groups(changed, alive))
    with pytest.raises(ValueError, match="divider_input_dim"):
        GACGModule(D, N, divider_input_dim=D + 1)


def test_message_dims():
    assert GACGModule(80, N).message_dim == 24  # int(0.3 * 80), as the released 8m configuration
    assert G2ACGModule(85, N, heads=8, message_coef=0.5).message_dim == 40  # 42 rounded down to 8 heads
    assert DICGModule(D, N).message_dim == D
    assert G2ACGModule(D, N, window=7).history_len == 8


@pytest.mark.parametrize("config", CONFIGS)
def test_dead_agents_get_zero_messages_and_all_dead_is_finite(config):
    th.manual_seed(0)
    module = make(config)
    obs, alive = episode_batch()
    out = module(obs, alive)
    assert (out.messages[~alive] == 0).all()
    assert out.messages[alive].abs().sum() > 0
    dead = th.zeros_like(alive)
    out = module(th.zeros_like(obs), dead)
    assert (out.messages == 0).all()
    assert th.isfinite(out.aux_loss) and all(th.isfinite(th.tensor(v)) for v in out.stats.values())
    params = [p for p in module.parameters() if p.requires_grad]
    out = module(obs.clone().requires_grad_(), dead)
    grads = th.autograd.grad(out.messages.sum() + out.aux_loss, params, allow_unused=True)
    assert all(g is None or th.isfinite(g).all() for g in grads)


@pytest.mark.parametrize("config", ["gacg-official", "gacg-paper", "g2acg-official"])
def test_sampled_graph_is_symmetric_sparse_and_masked(config):
    th.manual_seed(0)
    module = make(config)
    obs, alive = episode_batch()
    graph = module.sample_graph(obs, module.feature_extractor(obs), alive)
    edges = graph.edges
    assert th.allclose(edges, edges.transpose(-1, -2))
    kept = edges[edges > 0]
    assert (kept > module.edge_threshold).all() and (kept <= 1 + 1e-6).all()
    pair = alive[..., :, None] & alive[..., None, :]
    assert (edges[~pair] == 0).all()
    assert 0 < kept.numel() < pair.sum()
    assert graph.has_window[:, WINDOW:].all() and not graph.has_window[:, :WINDOW].any()
    assert th.allclose(graph.groups[graph.has_window].sum(-1), alive[graph.has_window].float())


@pytest.mark.parametrize("config", CONFIGS)
def test_stats_report_the_graph(config):
    out = make(config)(*episode_batch())
    expected = {"attention_entropy"} if config == "dicg" else {
        "edge_density", "attention_entropy", "group_size_max", "groups_used", "group_loss"
    }
    if config.startswith("g2acg"):
        expected.add("gat_attention_entropy")
    assert set(out.stats) == expected
    assert all(isinstance(v, float) for v in out.stats.values())
    if "edge_density" in expected:
        assert 0 < out.stats["edge_density"] < 1
        assert 1 <= out.stats["groups_used"] <= 2


def grads_of(module, out):
    (out.messages.pow(2).sum() + out.aux_loss).backward()
    return {name: p.grad for name, p in module.named_parameters()}


def nonzero(grad):
    return grad is not None and grad.abs().sum() > 0


def test_official_gacg_gives_no_gradient_to_the_pair_predictor_and_the_divider():
    th.manual_seed(0)
    module = make("gacg-official")
    out = module(*episode_batch())
    assert not out.aux_loss.requires_grad and out.aux_loss < 0
    grads = grads_of(module, out)
    frozen = [n for n in grads if n.startswith(("pair_predictor", "group_divider"))]
    assert frozen and all(not nonzero(grads[n]) for n in frozen)
    trained = [n for n in grads if n.startswith(("feature_extractor", "convs"))]
    assert all(nonzero(grads[n]) for n in trained)
    assert not any(p.requires_grad for p in module.group_divider.parameters())


@pytest.mark.parametrize("config", ["gacg-paper", "g2acg-paper"])
def test_paper_mode_trains_the_pair_predictor_and_the_divider(config):
    th.manual_seed(0)
    module = make(config)
    out = module(*episode_batch())
    assert out.aux_loss.requires_grad
    grads = grads_of(module, out)
    assert all(nonzero(g) for n, g in grads.items()), [n for n, g in grads.items() if not nonzero(g)]


def test_dicg_aggregator_flag():
    obs, alive = episode_batch()
    for train in (True, False):
        th.manual_seed(0)
        module = DICGModule(D, N, train_aggregator=train)
        grads = grads_of(module, module(obs, alive))
        assert all(nonzero(g) == train for n, g in grads.items() if n.startswith("aggregator"))
        assert all(nonzero(g) for n, g in grads.items() if n.startswith(("encoder", "attention", "convs")))


def test_dicg_attention_is_over_the_complete_graph_of_alive_agents():
    th.manual_seed(0)
    module = DICGModule(D, N)
    obs, alive = episode_batch()
    pair = alive[..., :, None] & alive[..., None, :]
    weights = module.attention(module.encoder(obs), pair)
    assert (weights[pair] > 0).all() and (weights[~pair] == 0).all()
    assert th.allclose(weights.sum(-1)[alive], th.ones(int(alive.sum())))


def test_dicg_computes_live_steps_alone_with_the_messages_and_gradients_of_a_step_by_step_run():
    th.manual_seed(0)
    module = DICGModule(D, N).double()
    obs, alive = episode_batch()
    obs = obs.double()
    alive[1, T // 2 :] = False  # padding: steps without any live agent
    assert (~alive.any(-1)).any()
    batched = module(obs, alive).messages
    step_by_step = th.zeros_like(batched)
    for b in range(B):
        for t in range(T):
            step_by_step[b, t] = module(obs[b, t][None, None], alive[b, t][None, None]).messages[0, 0]
    th.testing.assert_close(batched, step_by_step, rtol=1e-12, atol=1e-12)
    assert (batched[~alive.any(-1)] == 0).all()
    grads = [th.autograd.grad(m.square().sum(), list(module.parameters())) for m in (batched, step_by_step)]
    for expected, actual in zip(*grads, strict=True):
        th.testing.assert_close(actual, expected, rtol=1e-10, atol=1e-12)



@pytest.mark.parametrize("config", ["gacg-official", "gacg-paper", "g2acg-official", "g2acg-paper"])
def test_group_graph_modules_propagate_live_steps_alone_as_over_the_whole_batch(config):
    """Graphs and messages computed for the live steps alone are those of the whole padded batch."""
    th.manual_seed(0)
    module = make(config, stochastic_graph=False).double().eval()
    with th.no_grad():  # non-zero biases: a dead agent's message is then zero only if it is masked
        for conv in module.convs:
            conv.bias.normal_()
    obs, alive = episode_batch()
    obs = obs.double()
    alive[1, T // 2 :] = False  # padding: steps without any live agent
    obs = obs * alive[..., None]
    out = module(obs, alive)
    messages = out.messages
    embedding = module.feature_extractor(obs)
    graph = module.sample_graph(obs, embedding, alive)
    full, propagation_stats = module.propagate(embedding, graph, alive)
    full = full * alive[..., None]
    th.testing.assert_close(messages, full, rtol=1e-12, atol=1e-12)
    th.testing.assert_close(out.aux_loss, module.group_loss(full, graph, alive), rtol=1e-12, atol=1e-12)
    full_stats = {**module.graph_stats(graph, alive), **propagation_stats}
    assert out.stats.keys() - {"group_loss"} == full_stats.keys()
    for name, value in full_stats.items():
        assert out.stats[name] == pytest.approx(float(value.detach()), rel=1e-6), name
    assert (messages[~alive.any(-1)] == 0).all() and messages.abs().sum() > 0
    params = [p for p in module.parameters() if p.requires_grad]
    grads = [th.autograd.grad(m.square().sum(), params, allow_unused=True) for m in (full, messages)]
    for expected, actual in zip(*grads, strict=True):
        assert (expected is None) == (actual is None)
        if expected is not None:
            th.testing.assert_close(actual, expected, rtol=1e-10, atol=1e-12)

@pytest.mark.parametrize("config", ["gacg-official", "gacg-paper", "g2acg-official", "g2acg-paper"])
def test_a_target_copy_given_the_online_pass_computes_its_own_messages(config):
    """``messages(..., reuse=online.reusable)`` of a target copy whose trained parameters (and, where the
    divider trains, its divider) have drifted from the online copy's equals the target's own messages:
    only what depends on the batch alone, and a frozen divider's groups, is taken over."""
    import copy

    th.manual_seed(0)
    online = make(config).double()
    target = copy.deepcopy(online).eval()
    with th.no_grad():
        for param in target.parameters():
            if param.requires_grad:  # what trains drifts apart; a frozen divider stays equal in both copies
                param.add_(th.randn_like(param))
    frozen_divider = not online.train_group_divider
    assert frozen_divider == all(
        th.equal(a, b) for a, b in zip(online.group_divider.parameters(), target.group_divider.parameters())
    )
    obs, alive = episode_batch()
    obs = obs.double()
    out = online(obs, alive)
    assert (out.reusable.groups is not None) == frozen_divider
    th.manual_seed(1)
    reused = target.messages(obs, alive, out.reusable)
    th.manual_seed(1)
    own = target.messages(obs, alive)
    th.manual_seed(1)
    forward = target(obs, alive).messages
    th.testing.assert_close(reused, own, rtol=0, atol=0)
    th.testing.assert_close(own, forward, rtol=0, atol=0)
    assert reused.abs().sum() > 0
    if not frozen_divider:  # the groups of the online divider would give other messages
        online_groups = online.divide_groups(obs, alive, steps=alive.any(-1))[:, None]
        forced = dataclasses.replace(out.reusable, groups=online_groups)
        th.manual_seed(1)
        assert not th.allclose(target.messages(obs, alive, forced), own)
    other_obs, other_alive = obs[:2], alive[:2]
    with pytest.raises(ValueError, match="reuse holds graph inputs of a batch"):
        target.messages(other_obs, other_alive, out.reusable)


def test_modules_without_reusable_parts_ignore_reuse():
    obs, alive = episode_batch()
    for config in ("dicg",):
        module = make(config)
        out = module(obs, alive)
        assert out.reusable is None
        th.testing.assert_close(module.messages(obs, alive, out.reusable), out.messages)
    none = NoCoordination(D, N)
    assert none.messages(obs, alive).shape == (B, T, N, 0)


def test_g2acg_attention_is_over_the_sampled_neighbourhood():
    th.manual_seed(0)
    module = make("g2acg-official")
    obs, alive = episode_batch()
    embedding = module.feature_extractor(obs)
    graph = module.sample_graph(obs, embedding, alive)
    allowed = module.neighbourhood(graph, alive)
    assert th.equal(allowed, (graph.edges > 0) | (th.eye(N, dtype=th.bool) & alive[..., None]))
    attention = module.attention(embedding, allowed)  # (B, T, h, N, N)
    assert (attention[~allowed[..., None, :, :].expand_as(attention)] == 0).all()
    assert th.allclose(attention.sum(-1).transpose(-1, -2)[alive], th.ones(int(alive.sum()), 2), atol=1e-6)
    # the default reading M = mu: with a row softmax over symmetric neighbourhoods the degree
    # normalisation leaves mu unchanged, which is why the module skips it
    assert th.equal(graph.edges > 0, (graph.edges > 0).transpose(-1, -2))
    assert th.allclose(gcn_normalize(attention), attention, atol=1e-6)
    assert module.propagation_matrix(attention, graph, alive) is attention


def test_g2acg_weight_by_edges_normalises_mu_times_the_sampled_weights():
    th.manual_seed(0)
    module = G2ACGModule(D, N, window=WINDOW, weight_by_edges=True)
    obs, alive = episode_batch()
    embedding = module.feature_extractor(obs)
    graph = module.sample_graph(obs, embedding, alive)
    allowed = module.neighbourhood(graph, alive)
    attention = module.attention(embedding, allowed)
    b, t = 0, WINDOW + 1
    M = attention[b, t, 0] * (graph.edges[b, t] + th.diag(alive[b, t].float()))
    inv_sqrt = th.where(M.sum(-1) > 0, M.sum(-1).rsqrt(), th.zeros(N))
    expected = inv_sqrt[:, None] * M * inv_sqrt[None, :]
    assert th.allclose(module.propagation_matrix(attention, graph, alive)[b, t, 0], expected, atol=1e-6)


def test_group_covariance_is_positive_definite_and_identity_for_one_group():
    alive = th.ones(1, 1, 6, dtype=th.bool)
    pair = alive[..., :, None] & alive[..., None, :]
    one_group = th.zeros(1, 1, 6, 2)
    one_group[..., 0] = 1
    cov = group_covariance(one_group, pair, 1e-3, "graph")
    assert th.allclose(cov, th.eye(6).expand(1, 1, 6, 6), atol=1e-5)
    th.manual_seed(0)
    for scope in ("graph", "batch"):
        memberships = th.nn.functional.one_hot(th.randint(3, (4, 5, 6)), 3).float()
        alive = th.rand(4, 5, 6) > 0.3
        pair = alive[..., :, None] & alive[..., None, :]
        cov = group_covariance(memberships * alive[..., None], pair, 1e-3, scope)
        assert th.allclose(cov, cov.transpose(-1, -2))
        assert (th.linalg.eigvalsh(cov.double()) > 0).all()
    # two groups {0, 1, 2} and {3, 4}: (S S^T)_jk is the common group size, then divided by the max
    groups = th.nn.functional.one_hot(th.tensor([0, 0, 0, 1, 1]), 2).float()[None, None]
    pair = th.ones(1, 1, 5, 5, dtype=th.bool)
    cov = group_covariance(groups, pair, 1e-3, "graph")[0, 0]
    expected = th.zeros(5, 5)
    expected[:3, :3], expected[3:, 3:] = 3.0, 2.0
    assert th.allclose(cov, (expected + 1e-3 * th.eye(5)) / (3.0 + 1e-3), atol=1e-6)


def test_cholesky_sampler_matches_the_multivariate_normal_moments():
    th.manual_seed(0)
    groups = th.nn.functional.one_hot(th.tensor([0, 1, 0, 1, 1]), 2).double()[None, None]
    cov = group_covariance(groups, th.ones(1, 1, 5, 5, dtype=th.bool), 1e-3, "graph")[0, 0]
    mean = th.softmax(th.randn(5, 5, dtype=th.float64), -1)
    samples = 40_000
    noise = th.randn(samples, 5, 5, dtype=th.float64)
    drawn = gaussian_edges(mean.expand(samples, 5, 5), cholesky_factor(cov).expand(samples, 5, 5), noise)
    # what the released code draws: one MultivariateNormal per row, each with the shared covariance
    reference = th.distributions.MultivariateNormal(mean, covariance_matrix=cov.expand(5, 5, 5))
    reference = reference.sample((samples,))
    for edges in (drawn, reference):
        assert th.allclose(edges.mean(0), mean, atol=0.02)
        for i in range(5):  # every row i: covariance C
            assert th.allclose(th.cov(edges[:, i].T), cov, atol=0.03)


def test_full_window_counts_previous_steps_and_skips_dead_padding():
    alive = th.ones(2, 7, 3, dtype=th.bool)
    alive[1, :2] = False  # the episode of row 1 starts at index 2 (left padding)
    has_window = full_window(alive, 3)
    assert has_window[0].tolist() == [False, False, False, True, True, True, True]
    assert has_window[1].tolist() == [False, False, False, False, False, True, True]


@pytest.mark.parametrize("grad", [False, True])
@pytest.mark.parametrize("steps", [3, 9])
def test_group_divider_evaluates_its_linear_layer_on_the_previous_window(grad, steps):
    th.manual_seed(0)
    divider = GroupDivider(obs_dim=3, window=4, n_groups=2, hidden_dim=5)
    obs = th.randn(2, steps, 4, 3)
    with th.set_grad_enabled(grad):
        logits = divider(obs)
    padded = th.cat([th.zeros(2, 4, 4, 3), obs], dim=1)
    for t in range(steps):
        window = padded[:, t : t + 4].permute(0, 2, 1, 3).reshape(2, 4, 12)  # o_{t-4}..o_{t-1}, time-major
        expected = divider.out(th.relu(divider.hidden(window)))
        assert th.allclose(logits[:, t], expected, atol=1e-5)
    with th.set_grad_enabled(grad):
        assert th.allclose(divider.last_step(obs), logits[:, -1:], atol=1e-5)


@pytest.mark.parametrize("grad", [False, True])
def test_group_divider_on_marked_steps_equals_the_whole_batch_where_a_full_window_is_marked(grad):
    th.manual_seed(0)
    divider = GroupDivider(obs_dim=3, window=4, n_groups=2, hidden_dim=5)
    obs = th.randn(3, 9, 4, 3)  # the unmarked steps keep non-zero features (agent ids do)
    lengths = th.tensor([9, 6, 2])
    steps = th.arange(9)[None] < lengths[:, None]
    with th.set_grad_enabled(grad):
        packed = divider.on_steps(obs, steps)
        whole = divider(obs)
    assert packed.shape == (int(steps.sum()), 4, 2)
    windowed = full_window(steps[..., None], 4)[steps]
    assert windowed.sum() == 5 + 2  # episode 2 has no full window
    assert th.allclose(packed[windowed], whole[steps][windowed], atol=1e-6)
    # episode 1's step 5 reads steps 1-4 only: nothing of episode 0's or of episode 1's unmarked steps
    row = int(steps[0].sum()) + 5
    window = obs[1, 1:5].permute(1, 0, 2).reshape(4, 12)
    assert th.allclose(packed[row], divider.out(th.relu(divider.hidden(window))), atol=1e-6)


def test_group_distance_ratio_against_a_loop():
    th.manual_seed(0)
    x = th.randn(6, 4, dtype=th.float64)
    labels = th.tensor([0, 0, 1, 1, 1, -1])  # the last agent is dead
    groups = th.nn.functional.one_hot(labels.clamp_min(0), 2).double() * (labels >= 0)[:, None]
    dist = th.cdist(x, x)
    alive = labels >= 0
    intra = [dist[labels == k][:, labels == k].mean() for k in (0, 1)]
    inter = [dist[labels == k][:, alive & (labels != k)].mean() for k in (0, 1)]
    expected = (sum(inter) / 1**2) / (sum(intra) / 2 + 1e-5)
    assert float(group_distance_ratio(x, groups)) == pytest.approx(float(expected), rel=1e-6)
    one_group = th.nn.functional.one_hot(th.zeros(6, dtype=th.long), 2).double()
    assert float(group_distance_ratio(x, one_group)) == 1.0


@pytest.mark.parametrize("config", CONFIGS)
@pytest.mark.parametrize("left_padding", [False, True])
def test_batched_over_time_equals_step_by_step_with_a_history_window(config, left_padding):
    th.manual_seed(0)
    module = make(config, **({} if config == "dicg" else {"stochastic_graph": False})).double()
    obs, alive = episode_batch()
    obs = obs.double()
    batched = module(obs, alive).messages
    H = module.history_len
    for t in range(T):
        start = max(0, t - H + 1)
        window_obs, window_alive = obs[:, start : t + 1], alive[:, start : t + 1]
        if left_padding and window_obs.shape[1] < H:  # what a caller with a fixed-size history passes
            pad = H - window_obs.shape[1]
            window_obs = th.cat([window_obs.new_zeros(B, pad, N, D), window_obs], dim=1)
            window_alive = th.cat([window_alive.new_zeros(B, pad, N), window_alive], dim=1)
        step = module(window_obs, window_alive).messages[:, -1]
        assert th.allclose(step, batched[:, t], atol=1e-9), f"step {t}"
        # The acting path computes the final step alone.
        acting = module.step_messages(window_obs, window_alive)
        assert acting.shape == (B, 1, N, module.message_dim)
        assert th.allclose(acting[:, 0], batched[:, t], atol=1e-9), f"step_messages at step {t}"


@pytest.mark.parametrize("config", CONFIGS)
def test_seeded_runs_are_deterministic(config):
    obs, alive = episode_batch()

    def run(seed):
        th.manual_seed(seed)
        module = make(config)
        out = module(obs, alive)
        return out.messages, out.aux_loss

    first, second, other = run(3), run(3), run(4)
    assert th.equal(first[0], second[0]) and th.equal(first[1], second[1])
    assert not th.equal(first[0], other[0])
