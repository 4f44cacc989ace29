import pytest
import torch as th

from sb3_graphmarl.nn.graph import (
    BilinearAttention,
    DenseGATv2Attention,
    DenseGraphConv,
    attention_entropy,
    gcn_normalize,
    masked_softmax,
)


def alive_pair_mask(alive):
    return alive[..., :, None] & alive[..., None, :]


def test_masked_softmax_rows_sum_to_one_over_the_allowed_entries():
    th.manual_seed(0)
    scores = th.randn(6, 5, 5, requires_grad=True)
    mask = th.rand(6, 5, 5) > 0.4
    mask[0] = False  # a graph where nothing is allowed
    weights = masked_softmax(scores, mask)
    rows = mask.any(-1)
    assert th.allclose(weights.sum(-1)[rows], th.ones(int(rows.sum())))
    assert (weights[~mask] == 0).all()
    assert (weights[0] == 0).all()
    weights.pow(2).sum().backward()
    assert th.isfinite(scores.grad).all()


def test_masked_softmax_matches_softmax_over_the_allowed_entries_along_any_dim():
    th.manual_seed(1)
    scores = (th.randn(4, 6, 3) * 5).requires_grad_(True)
    mask = th.rand(4, 6, 3) > 0.5
    mask[:, 0, :] = True  # every column (dim -2) has an allowed entry
    # Masked entries far above and below the allowed ones must change nothing.
    scores_with_junk = th.where(mask, scores, th.where(th.rand(4, 6, 3) > 0.5, 1e4, -1e4))
    weights = masked_softmax(scores_with_junk, mask, dim=-2)
    reference = th.softmax(scores.masked_fill(~mask, float("-inf")), dim=-2)
    assert th.allclose(weights, reference, atol=1e-6)
    upstream = th.randn(4, 6, 3)
    (grad,) = th.autograd.grad((weights * upstream).sum(), scores)
    (reference_grad,) = th.autograd.grad((reference * upstream).sum(), scores)
    assert th.allclose(grad, reference_grad, atol=1e-5)


@pytest.mark.parametrize("dim", [-1, 1])
def test_masked_softmax_backward_passes_gradcheck_and_refuses_a_second_order(dim):
    """The hand-written backward, with a broadcast mask and a row where nothing is allowed."""
    th.manual_seed(2)
    scores = th.randn(3, 4, 5, dtype=th.double, requires_grad=True)
    mask = th.rand(3, 1, 5) > 0.3
    mask[0] = False
    mask[1, 0, 0] = True
    assert th.autograd.gradcheck(lambda x: masked_softmax(x, mask, dim=dim), (scores,))
    (grad,) = th.autograd.grad(masked_softmax(scores, mask, dim=dim).pow(2).sum(), scores, create_graph=True)
    with pytest.raises(RuntimeError, match="once_differentiable"):
        grad.sum().backward()


def test_attention_excludes_dead_agents():
    th.manual_seed(0)
    alive = th.tensor([[True, False, True, True], [False, False, False, False]])
    mask = alive_pair_mask(alive)
    x = th.randn(2, 4, 6)
    for weights in (BilinearAttention(6)(x, mask), DenseGATv2Attention(6, 3, heads=2)(x, mask)):
        per_head = weights if weights.dim() == 4 else weights[:, None]
        assert th.allclose(per_head[0][:, alive[0]].sum(-1), th.ones(per_head.shape[1], 3))
        assert (per_head[0][..., ~alive[0]] == 0).all() and (per_head[0][:, ~alive[0]] == 0).all()
        assert (per_head[1] == 0).all()


def test_gatv2_scores_follow_the_concatenated_formula():
    th.manual_seed(0)
    layer = DenseGATv2Attention(4, 3, heads=2, negative_slope=0.2)
    x = th.randn(5, 4)
    scores = layer.scores(x)  # (heads, i, j)
    W = th.cat([layer.query.weight, layer.key.weight], dim=1).view(2, 3, 8)  # W [x_i || x_j] per head
    for h in range(2):
        for i in range(5):
            for j in range(5):
                z = layer.att[h] @ th.nn.functional.leaky_relu(W[h] @ th.cat([x[i], x[j]]), 0.2)
                assert th.allclose(scores[h, i, j], z, atol=1e-5)


def test_gatv2_is_dynamic_where_gat_is_static():
    # Brody et al.: with GAT, e_ij = LeakyReLU(a1 . W x_i + a2 . W x_j) is monotone in a2 . W x_j,
    # so every query ranks the keys the same way.
    th.manual_seed(0)
    keys = th.tensor([[0.0], [1.0], [2.0]])
    for _ in range(50):
        W, a1, a2 = th.randn(4, 1), th.randn(4), th.randn(4)
        gat = th.nn.functional.leaky_relu((keys @ W.T @ a1)[:, None] + (keys @ W.T @ a2)[None, :], 0.2)
        assert (gat.argmax(-1) == gat.argmax(-1)[0]).all()
    # GATv2 can score z_ij = -0.8 |x_i - x_j|: each query attends most to the key closest to it.
    layer = DenseGATv2Attention(1, 2, heads=1)
    with th.no_grad():
        layer.query.weight.copy_(th.tensor([[1.0], [-1.0]]))
        layer.key.weight.copy_(th.tensor([[-1.0], [1.0]]))
        layer.att.copy_(th.tensor([[-1.0, -1.0]]))
    scores = layer.scores(keys)[0]
    assert th.allclose(scores, -0.8 * (keys - keys.T).abs())
    assert scores.argmax(-1).tolist() == [0, 1, 2]


def test_gcn_normalisation_against_a_hand_computation():
    adj = th.tensor([[1.0, 1.0, 0.0], [1.0, 0.0, 3.0], [0.0, 0.0, 0.0]])
    # degrees 2, 4, 0: entry ij is a_ij / sqrt(d_i d_j), zero for the isolated node
    expected = th.tensor([[1 / 2, 1 / (2 ** 0.5 * 2), 0.0], [1 / (2 ** 0.5 * 2), 0.0, 0.0], [0.0, 0.0, 0.0]])
    assert th.allclose(gcn_normalize(adj), expected)
    # a row-stochastic matrix has unit degrees: the normalisation is the identity map
    stochastic = th.softmax(th.randn(2, 4, 4), -1)
    assert th.allclose(gcn_normalize(stochastic), stochastic, atol=1e-6)


def test_graph_conv_equals_tanh_of_a_x_w_plus_b():
    th.manual_seed(0)
    conv = DenseGraphConv(3, 4)
    with th.no_grad():
        conv.bias.normal_()
    x, adj = th.randn(2, 5, 3), th.rand(2, 5, 5)
    expected = th.tanh(adj @ x @ conv.linear.weight.T + conv.bias)
    assert th.allclose(conv(x, adj), expected, atol=1e-6)


def test_multi_head_graph_conv_concatenates_per_head_convolutions():
    th.manual_seed(0)
    conv = DenseGraphConv(3, 2, heads=3, activation=th.relu)
    x, adj = th.randn(4, 5, 3), th.rand(4, 3, 5, 5)
    weight = conv.linear.weight.view(3, 2, 3)
    heads = [th.relu(adj[:, h] @ x @ weight[h].T + conv.bias.view(3, 2)[h]) for h in range(3)]
    assert th.allclose(conv(x, adj), th.cat(heads, dim=-1), atol=1e-6)


def test_attention_entropy():
    uniform = th.full((2, 4, 4), 0.25)
    mask = th.ones(2, 4, 4, dtype=th.bool)
    assert float(attention_entropy(uniform, mask)) == pytest.approx(float(th.log(th.tensor(4.0))), rel=1e-5)
    assert float(attention_entropy(th.zeros(2, 4, 4), th.zeros(2, 4, 4, dtype=th.bool))) == 0.0
