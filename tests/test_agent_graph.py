"""ELDEN's graph: the batched Jacobian against finite differences, reductions, disagreement."""

import numpy as np
import pytest
import torch
from agent_testlib import mixed_spec, random_batch, tiny_config

from elden_kitchen.agent.graph import (
    _output_values,
    dependency_graph,
    dependency_scores,
    graph_disagreement,
    graph_disagreement_rows,
    input_jacobian,
    intervention_scores,
    member_variance,
    reduce_jacobian,
)
from elden_kitchen.agent.model import EnsembleDynamics

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _model(spec, seed=1):
    m = EnsembleDynamics(spec, tiny_config(), seed=seed).double()
    obs, act, nxt = random_batch(spec, 64, seed=5)
    m.fit_normalization(obs, act, nxt)
    return m


def _fd_jacobian(m, x, h=1e-6):
    """Central differences of the prediction w.r.t. each token input slot: (K, E, B, N, T, D)."""
    pred = lambda z: m.prediction(m(z).raw)  # noqa: E731
    e, b, n, k = pred(x).shape
    t, d = x.shape[1:]
    out = torch.zeros(k, e, b, n, t, d, dtype=x.dtype)
    for ti in range(t):
        for di in range(d):
            xp, xm = x.clone(), x.clone()
            xp[:, ti, di] += h
            xm[:, ti, di] -= h
            out[..., ti, di] = ((pred(xp) - pred(xm)) / (2 * h)).permute(3, 0, 1, 2)
    return out


@pytest.mark.parametrize("action", ["discrete", "continuous"])
def test_batched_jacobian_equals_finite_differences(action):
    spec = mixed_spec(4, 0) if action == "discrete" else mixed_spec(0, 3)
    m = _model(spec)
    obs, act, _ = random_batch(spec, 6, seed=2)
    x = m.encode(obs, act)
    # Random (not one-hot) token inputs too: the Jacobian must hold anywhere, not only on data.
    x_rand = x + 0.3 * torch.randn(x.shape, generator=torch.Generator().manual_seed(0), dtype=x.dtype)
    for z in (x, x_rand):
        jac = input_jacobian(m, z)
        fd = _fd_jacobian(m, z)
        assert jac.shape == (m.layout.o_max, 2, 6, 3, 4, m.layout.d_max)
        assert torch.allclose(jac, fd, atol=1e-6, rtol=1e-5), (jac - fd).abs().max()
        assert jac.abs().max() > 1e-3  # not trivially zero


def test_reduction_follows_the_documented_rule():
    spec = mixed_spec()
    m = _model(spec)
    obs, act, _ = random_batch(spec, 5, seed=3)
    x = m.encode(obs, act)
    fd = _fd_jacobian(m, x).abs()
    scores = reduce_jacobian(m, input_jacobian(m, x), x, "max")  # (B, E, N, T)
    assert scores.shape == (5, 2, 3, 4)
    raw = _fd_jacobian(m, x)
    # Token 0 (factor a) is continuous: max |J| over outputs and its two slots.
    assert torch.allclose(scores[..., 0], fd[..., 0, :2].amax(dim=(0, -1)).permute(1, 0, 2), atol=1e-6)
    # Token 3 (the discrete action): max over classes c of |J_c - J_active|.
    a = torch.as_tensor(act)
    active = raw[..., 3, :4].gather(-1, a.view(1, 1, 5, 1, 1).expand(*raw.shape[:4], 1))
    edge = (raw[..., 3, :4] - active).abs().amax(dim=(0, -1)).permute(1, 0, 2)
    assert torch.allclose(scores[..., 3], edge, atol=1e-6)


def test_a_parent_the_network_cannot_see_scores_exactly_zero():
    spec = mixed_spec()
    m = _model(spec)
    with torch.no_grad():
        m.net.encoder.weights[-1][:, 0, 2] = 0.0  # child a no longer sees factor c's feature ...
        m.net.encoder.biases[-1][:, 0, 2] = 0.0  # ... at all
    obs, act, _ = random_batch(spec, 8, seed=4)
    s = dependency_scores(m, obs, act)
    assert s.shape == (8, 2, 3, 4)
    assert (s[:, :, 0, 2] == 0).all()
    assert (s[:, :, 0, [1, 3]] > 0).all()


def test_norm_reduction_is_the_frobenius_norm_of_the_block():
    spec = mixed_spec(0, 3)
    m = _model(spec)
    obs, act, _ = random_batch(spec, 4)
    x = m.encode(obs, act)
    jac = input_jacobian(m, x)
    s = reduce_jacobian(m, jac, x, "norm")
    want = jac[..., 0, :2].square().sum(dim=(0, -1)).sqrt().permute(1, 0, 2)
    assert torch.allclose(s[..., 0], want)


def test_graph_and_disagreement():
    scores = torch.tensor([[[[0.0, 0.2, 0.01], [0.5, 0.0, 0.0]], [[0.0, 0.0, 0.3], [0.5, 0.0, 0.0]]]])
    g = dependency_graph(scores, 0.1)  # (B=1, E=2, N=2, 3)
    assert g.tolist() == [
        [[[False, True, False], [True, False, False]], [[False, False, True], [True, False, False]]]
    ]
    # Members disagree on entries (0,1) and (0,2): unbiased variance of {0,1} is 0.5; 4 non-self entries.
    assert graph_disagreement(g).tolist() == pytest.approx([2 * 0.5 / 4])
    assert graph_disagreement(g, exclude_self=False).tolist() == pytest.approx([2 * 0.5 / 6])
    assert graph_disagreement(g[:, :1]).tolist() == [0.0]  # one member cannot disagree
    # by child row: all of it sits in row 0 (the members agree on row 1), and the rows sum to the total
    assert graph_disagreement_rows(g)[0].tolist() == pytest.approx([2 * 0.5 / 4, 0.0])
    assert graph_disagreement_rows(g, exclude_self=False)[0].tolist() == pytest.approx([2 * 0.5 / 6, 0.0])
    rng = torch.Generator().manual_seed(0)
    many = torch.rand((16, 5, 4, 5), generator=rng) > 0.6
    assert torch.allclose(graph_disagreement_rows(many).sum(-1), graph_disagreement(many))
    # per entry, in the dtype asked for: what benchmarks/reward_columns.py tabulates
    var = member_variance(g, torch.float64)
    assert var.dtype == torch.float64 and var[0].tolist() == [[0.0, 0.5, 0.5], [0.0, 0.0, 0.0]]
    assert member_variance(g[:, :1]).abs().sum() == 0.0


def test_scores_ignore_the_next_state():
    """ELDEN differentiates the prediction, so its graph needs no s' (unlike the original)."""
    spec = mixed_spec()
    m = _model(spec)
    obs, act, _ = random_batch(spec, 4)
    a = dependency_scores(m, obs, act)
    b = dependency_scores(m, obs.copy(), act.copy())
    assert torch.equal(a, b)
    assert np.isfinite(a.numpy()).all()


def test_top_classes_keep_every_continuous_slot_and_the_likeliest_classes():
    from elden_kitchen.agent.graph import selected_outputs

    spec = mixed_spec()  # b: 1 continuous + 3 classes; c: 2 classes
    m = _model(spec)
    obs, act, _ = random_batch(spec, 5, seed=3)
    raw = m(m.encode(obs, act)).raw  # (E, B, N, Omax)
    full = selected_outputs(m, raw, 0)
    assert torch.equal(full, m.net.out_mask.bool().expand(raw.shape))
    top1 = selected_outputs(m, raw, 1)
    # Child b: its continuous slot 0, and only the most likely of the 3 classes at slots 1..3.
    assert top1[..., 1, 0].all()
    assert torch.equal(top1[..., 1, 1:4].float().argmax(-1), raw[..., 1, 1:4].argmax(-1))
    assert (top1[..., 1, 1:4].sum(-1) == 1).all()
    assert torch.equal(selected_outputs(m, raw, 2)[..., 2, :2], full[..., 2, :2])  # 2 of 2 classes


def test_top_class_jacobian_is_the_full_jacobian_on_the_selected_slots():
    from elden_kitchen.agent.graph import selected_outputs

    spec = mixed_spec()
    m = _model(spec)
    obs, act, _ = random_batch(spec, 4, seed=6)
    x = m.encode(obs, act)
    full = input_jacobian(m, x)  # (Omax, E, B, N, T, D)
    sel = selected_outputs(m, m(x).raw, 1)  # (E, B, N, Omax)
    s_top = reduce_jacobian(m, input_jacobian(m, x, "jacobian", top=1), x, "max")
    masked = full * sel.permute(3, 0, 1, 2)[..., None, None]
    assert torch.allclose(s_top, reduce_jacobian(m, masked, x, "max"), atol=1e-12)
    assert (s_top <= reduce_jacobian(m, full, x, "max") + 1e-12).all()


def test_probe_score_estimates_the_column_norm_without_bias():
    """Over many Rademacher probes the probe score's square converges to the exact squared l2
    norm over outputs (max over the parent's slots of it, for reduce='max')."""
    spec = mixed_spec(0, 3)
    m = _model(spec)
    obs, act, _ = random_batch(spec, 3, seed=7)
    x = m.encode(obs, act)
    full = input_jacobian(m, x)
    exact = reduce_jacobian(m, full, x, "norm")  # Frobenius norm of each block
    gen = torch.Generator().manual_seed(0)
    probe = reduce_jacobian(m, input_jacobian(m, x, "probe", probes=4000, gen=gen), x, "norm", probe=True)
    assert torch.allclose(probe.square(), exact.square(), rtol=0.1, atol=1e-6)
    one = reduce_jacobian(m, input_jacobian(m, x, "probe", probes=1, gen=gen), x, "norm", probe=True)
    assert not torch.allclose(one, exact, rtol=1e-3)  # one probe is an estimate, not the norm


def test_probe_scores_are_deterministic_and_see_what_the_network_sees():
    spec = mixed_spec()
    m = _model(spec)
    m.config = m.config.replace(graph_score="probe", graph_probes=2, graph_top_classes=2)
    with torch.no_grad():
        m.net.encoder.weights[-1][:, 0, 2] = 0.0
        m.net.encoder.biases[-1][:, 0, 2] = 0.0
    obs, act, _ = random_batch(spec, 8, seed=4)
    a = dependency_scores(m, obs, act)
    assert torch.equal(a, dependency_scores(m, obs, act))
    assert (a[:, :, 0, 2] == 0).all()
    assert (a[:, :, 0, [1, 3]] > 0).all()
    exact = dependency_scores(m, obs, act, score="jacobian")
    assert not torch.equal(a, exact)


@pytest.mark.parametrize("action", ["discrete", "continuous"])
def test_intervention_scores_are_the_prediction_changes_under_each_parent_s_interventions(action):
    spec = mixed_spec() if action == "discrete" else mixed_spec(action_n=0, action_size=2)
    m = _model(spec)
    with torch.no_grad():
        m.net.encoder.weights[-1][:, 0, 2] = 0.0  # child a cannot see factor c
        m.net.encoder.biases[-1][:, 0, 2] = 0.0
    obs, act, _ = random_batch(spec, 6, seed=4)
    s = intervention_scores(m, obs, act, rows=7)  # several chunks
    assert s.shape == (6, 2, 3, 4)
    # (zero up to rounding: the batched matmuls round by batch size)
    assert (s[:, :, 0, 2] < 1e-12).all() and (s[:, :, 0, [1, 3]] > 1e-6).all()
    assert torch.allclose(s, dependency_scores(m, obs, act, score="intervention"), rtol=0, atol=1e-12)

    # By hand: every other class of factor c (token 2, categorical with 2 classes) and, for a
    # continuous slot (factor a's first, token 0), shifts of +-0.05 and +-0.2 of its std.
    x = m.encode(obs, act)
    values = lambda z: _output_values(m, m(z).raw)  # noqa: E731
    base = values(x)
    by_hand_c = torch.zeros(2, 6, 3, dtype=x.dtype)
    for c in (0, 1):
        xc = x.clone()
        xc[:, 2, :2] = torch.nn.functional.one_hot(torch.tensor(c), 2).to(x.dtype)
        by_hand_c = torch.maximum(by_hand_c, (values(xc) - base).abs().amax(-1))
    assert torch.allclose(s[:, :, :, 2], by_hand_c.permute(1, 0, 2), rtol=0, atol=1e-12)
    by_hand_a = torch.zeros(2, 6, 3, dtype=x.dtype)
    for slot in (0, 1):  # factor a: two continuous slots
        for d in (0.05, -0.05, 0.2, -0.2):
            xa = x.clone()
            xa[:, 0, slot] += d
            by_hand_a = torch.maximum(by_hand_a, (values(xa) - base).abs().amax(-1))
    assert torch.allclose(s[:, :, :, 0], by_hand_a.permute(1, 0, 2), rtol=0, atol=1e-12)
    # Categorical outputs are compared as probabilities: a change is at most 1.
    assert float(s[:, :, 2].max()) <= 1.0


def test_intervention_sizes_per_slot_in_the_slot_s_own_unit():
    """`slot_shifts` sizes each continuous state slot's interventions in its own unit: sizes of 0.05
    and 0.2 of each slot's std are the default score exactly; no sizes leave a slot unintervened;
    categorical parents and the action are intervened as without them."""
    spec = mixed_spec()  # flat state: a.p (2), b.p (1), b.s (categorical), c.k (categorical)
    m = _model(spec)
    obs, act, _ = random_batch(spec, 5, seed=6)
    std = m.in_std.tolist()
    default = intervention_scores(m, obs, act)
    cont = {0, 1, 2}
    sized = [(0.05 * std[k], 0.2 * std[k]) if k in cont else () for k in range(spec.flat_size)]
    assert torch.allclose(intervention_scores(m, obs, act, slot_shifts=sized), default, rtol=0, atol=1e-12)
    # a.p unintervened: factor a's column is 0; b keeps its class interventions, c and the action theirs
    none_on_a = [() if k in (0, 1) else sized[k] for k in range(spec.flat_size)]
    s = intervention_scores(m, obs, act, slot_shifts=none_on_a)
    assert (s[..., 0] == 0).all() and torch.equal(s[..., 1:], default[..., 1:])
    with pytest.raises(ValueError, match="one entry per flat state slot"):
        intervention_scores(m, obs, act, slot_shifts=sized[:-1])


def test_a_trained_elden_scored_with_sized_interventions():
    """`Elden.with_score("intervention", slot_shifts=...)` scores the same model with the sizes given;
    sizes for a derivative score are refused."""
    from elden_kitchen.agent.method import Elden

    spec = mixed_spec()
    elden = Elden(spec, tiny_config(), seed=0)
    elden.model = _model(spec)
    obs, act, _ = random_batch(spec, 4, seed=7)
    none_on_a = [(), (), (0.1,), (), ()]
    scored = elden.with_score("intervention", slot_shifts=none_on_a)
    assert scored.name == "elden:intervention:sized"
    want = intervention_scores(elden.model, obs, act, slot_shifts=none_on_a)
    assert torch.equal(scored.member_scores(obs, act), want) and (want[..., 0] == 0).all()
    with pytest.raises(ValueError, match="sizes the interventions"):
        elden.with_score("jacobian", slot_shifts=none_on_a)
