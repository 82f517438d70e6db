"""The dynamics ensemble: shapes from the spec, members, penalty, skipped steps, files, config."""

import numpy as np
import pytest
import torch
from agent_testlib import mixed_spec, random_batch, tiny_config

from elden_kitchen.agent.config import DynamicsConfig, LinearSchedule
from elden_kitchen.agent.errors import AgentConfigError
from elden_kitchen.agent.graph import input_jacobian
from elden_kitchen.agent.method import Elden
from elden_kitchen.agent.model import ChannelAttention, EnsembleDynamics, weights_cm_to_batch_major
from elden_kitchen.agent.training import StepContext, Trainer, jacobian_penalty

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _fitted(spec=None, seed=0, **cfg):
    spec = spec or mixed_spec()
    m = EnsembleDynamics(spec, tiny_config(**cfg), seed=seed)
    obs, act, nxt = random_batch(spec, 128, seed=1)
    m.fit_normalization(obs, act, nxt)
    return m


def test_shapes_and_encoding_follow_the_spec():
    spec = mixed_spec()  # a: 2 cont | b: 1 cont + 3 classes | c: 2 classes | action: 4 classes
    m = _fitted(spec)
    lay = m.layout
    assert (lay.n, lay.t, lay.d_max, lay.o_max, lay.out_sizes) == (3, 4, 4, 4, (2, 4, 2))
    obs = np.array([[0.5, -1.0, 2.0, 2.0, 1.0]], np.float32)
    x = m.encode(obs, np.array([3]))
    assert x.shape == (1, 4, 4)
    assert x[0, 1, 1:].tolist() == [0, 0, 1]  # b.s = class 2, one-hot after b.p
    assert x[0, 2].tolist() == [0, 1, 0, 0]  # c.k = class 1
    assert x[0, 3].tolist() == [0, 0, 0, 1]  # action 3
    expected_b = (2.0 - m.in_mean[2]) / m.in_std[2]
    assert float(x[0, 1, 0]) == pytest.approx(float(expected_b))
    out = m(x)
    assert out.raw.shape == (2, 1, 3, 4)
    assert (out.raw[:, :, 0, 2:] == 0).all() and (out.raw[:, :, 2, 2:] == 0).all()  # padded outputs
    obs_b, act_b, nxt_b = random_batch(spec, 7)
    raw = m(m.encode(obs_b, act_b)).raw
    assert m.nll(raw, m.targets(obs_b, nxt_b)).shape == (2, 7, 3)
    pred = m.predict(obs_b, act_b)
    assert pred.shape == (2, 7, 5)
    cat = pred[..., [3, 4]]
    assert torch.equal(cat, cat.round()) and cat[..., 0].max() <= 2 and cat[..., 1].max() <= 1


@pytest.mark.parametrize("bias", [False, True])
@pytest.mark.parametrize("queries", [1, 5])
def test_channel_major_attention_is_the_written_out_attention(bias, queries):
    """The model's fast path (`forward_cm`: broadcast products over the tokens, in the activations'
    own layout) gives the reference einsum path's outputs, weights and gradients, logit bias included."""
    e, n, t, b, f = 2, 3, 5, 7, 12
    gen = torch.Generator().manual_seed(0)
    attn = ChannelAttention(e, n, f, heads=3, dk=4, f_out=6, bias=bias, gen=gen).double()
    kv = torch.randn(e, b, n, t, f, generator=gen, dtype=torch.float64, requires_grad=True)
    q = kv if queries == t else torch.randn(e, b, n, queries, f, generator=gen, dtype=torch.float64)
    logit_bias = torch.randn(e, b, n, queries, t, generator=gen, dtype=torch.float64)
    ref, w_ref = attn(q, kv, logit_bias)  # (E, B, N, Q, F_out), (E, B, N, heads, Q, T)
    cm = lambda x: x.permute(0, 2, 3, 1, 4)  # noqa: E731  (E, B, N, L, F) -> (E, N, L, B, F)
    q_cm = cm(q) if queries != t else None
    kv_cm = cm(kv)
    out, w = attn.forward_cm(kv_cm if q_cm is None else q_cm, kv_cm, logit_bias.transpose(1, 2))
    assert torch.allclose(out.permute(0, 3, 1, 2, 4), ref, atol=1e-12)
    assert torch.allclose(weights_cm_to_batch_major(w), w_ref, atol=1e-12)
    cot = torch.randn(ref.shape, generator=gen, dtype=torch.float64)
    g_ref = torch.autograd.grad(ref, [kv, *attn.parameters()], cot)
    g_cm = torch.autograd.grad(out.permute(0, 3, 1, 2, 4), [kv, *attn.parameters()], cot)
    for a, c in zip(g_ref, g_cm):
        assert torch.allclose(a, c, atol=1e-10)
    assert float(g_ref[0].abs().max()) > 0  # the input gradient is compared, not two zeros


def test_continuous_targets_are_standardized_changes():
    spec = mixed_spec(0, 2)
    m = _fitted(spec)
    obs, _, nxt = random_batch(spec, 3)
    t = m.targets(obs, nxt)
    want = (nxt[:, 0] - obs[:, 0]) / float(m.d_std[0])
    assert np.allclose(t.cont[:, 0].numpy(), want, atol=1e-5)
    assert t.cat.shape == (3, 2, 3)
    assert t.cat.sum(-1).tolist() == [[1.0, 1.0]] * 3


def test_ensemble_members_differ():
    m = _fitted()
    obs, act, _ = random_batch(mixed_spec(), 16)
    raw = m(m.encode(obs, act)).raw
    assert not torch.allclose(raw[0], raw[1])
    w = m.net.encoder.weights[0]
    assert not torch.equal(w[0], w[1])
    # Same seed, same model; another seed, another one.
    assert torch.equal(_fitted(seed=0).net.w_head, m.net.w_head)
    assert not torch.equal(_fitted(seed=3).net.w_head, m.net.w_head)


def test_penalty_estimate_is_unbiased_and_its_gradient_reaches_the_weights():
    m = _fitted().double()
    obs, act, _ = random_batch(mixed_spec(), 8)
    x = m.encode(obs, act)
    exact = input_jacobian(m, x).abs().sum(dim=(0, -1, -2)).sum(-1).mean(1).sum(0)  # sum_j,i mean_b sum_e
    xe = x.unsqueeze(0).expand(2, *x.shape)
    gen = torch.Generator().manual_seed(0)
    est = torch.stack([jacobian_penalty(m, xe, gen)[0].detach() for _ in range(400)]).mean()
    assert float(est) == pytest.approx(float(exact), rel=0.05)

    pen, _ = jacobian_penalty(m, xe, gen)
    grads = torch.autograd.grad(pen, list(m.net.parameters()), allow_unused=True)
    named = dict(zip([n for n, _ in m.net.named_parameters()], grads))
    for name in ("encoder.weights.0", "encoder.weights.1", "self_attn.0.wv", "readout.wq", "w_head"):
        assert named[name] is not None and named[name].abs().sum() > 0, name


def _trainer(**cfg):
    spec = mixed_spec()
    method = Elden(spec, tiny_config(lam=1e-2, lam_anneal=(0.0, 0.0), **cfg), seed=0)
    obs, act, nxt = random_batch(spec, 64)
    method.model.fit_normalization(obs, act, nxt)
    x = method.model.encode(obs, act)[:32].view(2, 16, 4, 4)
    t = method.model.targets(obs, nxt)
    targets = type(t)(t.cont[:32].view(2, 16, -1), t.cat[:32].view(2, 16, *t.cat.shape[1:]))
    return method, Trainer(method, seed=0, n_batches=10), x, targets


def _snapshot(module):
    return [p.detach().clone() for p in module.parameters()]


def test_a_step_updates_the_weights_and_uses_the_penalty():
    method, trainer, x, targets = _trainer()
    before = _snapshot(method)
    stats = trainer.step(x, targets)
    assert stats is not None and stats["lam"] == pytest.approx(1e-2) and stats["penalty"] > 0
    assert any(not torch.equal(a, b) for a, b in zip(before, method.parameters()))


def test_the_penalty_every_kth_step_weighs_k_times_and_skips_the_others():
    method, _, x, targets = _trainer()
    sparse, _, _, _ = _trainer(penalty_every=4)
    sparse.model.load_state_dict(method.model.state_dict())
    ctx = lambda step: StepContext(step, 10, np.random.default_rng(0), torch.Generator().manual_seed(0))  # noqa: E731
    loss1, s1 = method.loss(x, targets, ctx(0))
    loss4, s4 = sparse.loss(x, targets, ctx(0))
    assert s4["penalty"] == pytest.approx(s1["penalty"]) and s4["lam"] == s1["lam"] == pytest.approx(1e-2)
    e = method.config.ensemble_size
    pen = s1["penalty"] * e * 1e-2  # lam * penalty, summed over members
    assert float(loss1.detach()) == pytest.approx(s1["nll"] * e + pen, rel=1e-5)
    assert float(loss4.detach()) == pytest.approx(s1["nll"] * e + 4 * pen, rel=1e-5)
    for step in (1, 2, 3):  # no penalty: the loss is the NLL alone and no penalty is reported
        loss, stats = sparse.loss(x, targets, ctx(step))
        assert "penalty" not in stats and float(loss.detach()) == pytest.approx(stats["nll"] * e, rel=1e-6)
    assert "penalty" in sparse.loss(x, targets, ctx(8))[1]
    with pytest.raises(AgentConfigError, match="penalty_every must be >= 1 \\(1 = every step\\), got 0"):
        DynamicsConfig(penalty_every=0)


def test_a_non_finite_loss_is_skipped_and_leaves_the_weights_untouched():
    method, trainer, x, targets = _trainer()
    trainer.step(x, targets)  # Adam state exists
    before = _snapshot(method)
    state = {k: v.clone() for k, v in trainer.opt.state[trainer.params[0]].items()}
    bad = x.clone()
    bad[0, 0, 0, 0] = float("nan")
    assert trainer.step(bad, targets) is None
    assert trainer.log.skipped == 1 and trainer.log.steps == 1
    assert all(torch.equal(a, b) for a, b in zip(before, method.parameters()))
    assert all(torch.equal(v, trainer.opt.state[trainer.params[0]][k]) for k, v in state.items())


def test_a_non_finite_gradient_is_skipped_too():
    method, trainer, x, targets = _trainer()
    before = _snapshot(method)
    hook = method.model.net.w_head.register_hook(lambda g: g * float("inf"))
    assert trainer.step(x, targets) is None
    hook.remove()
    assert trainer.log.skipped == 1
    assert all(torch.equal(a, b) for a, b in zip(before, method.parameters()))
    assert trainer.step(x, targets) is not None  # training goes on


def test_save_and_load_round_trip(tmp_path):
    m = _fitted()
    path = m.save(tmp_path / "model.pt")
    assert [p.name for p in tmp_path.iterdir()] == ["model.pt"]  # no temp file left behind
    back = EnsembleDynamics.load(path)
    obs, act, _ = random_batch(mixed_spec(), 5)
    assert torch.equal(back(back.encode(obs, act)).raw, m(m.encode(obs, act)).raw)
    assert back.config == m.config and back.spec == m.spec
    assert torch.equal(back.d_std, m.d_std) and bool(back.normalized)
    (tmp_path / "junk.pt").write_bytes(b"not a model")
    with pytest.raises(AgentConfigError, match="not a readable model file"):
        EnsembleDynamics.load(tmp_path / "junk.pt")


def test_config_presets_follow_table_2_and_validate():
    k = DynamicsConfig()
    assert (k.encoder_mlp, k.attn_heads, k.attn_dim, k.attn_out, k.post_attn_mlp) == (
        (128, 128),
        4,
        32,
        128,
        (128, 128),
    )
    assert (k.lr, k.batch_size, k.ensemble_size, k.attn_bias, k.mixup_alpha) == (3e-4, 32, 5, False, 0.0)
    paper = k.with_paper_budget()
    s = paper.lam_schedule()
    assert (paper.n_batches, s.start, s.end) == (500_000, 100_000, 200_000)
    g = DynamicsConfig.grid().with_paper_budget()
    assert (g.encoder_mlp, g.attn_dim, g.attn_out, g.mixup_alpha) == ((64, 64), 16, 64, 1.0)
    assert (g.lam_schedule().start, g.lam_schedule().end) == (50_000, 100_000)
    cpu = DynamicsConfig.kitchen_cpu()  # eval-detection's default: width 32, penalty every 4th step
    assert (cpu.encoder_mlp, cpu.attn_dim, cpu.attn_out, cpu.post_attn_mlp) == ((32, 32), 8, 32, (32, 32))
    assert (cpu.penalty_every, cpu.n_batches, cpu.lam, cpu.lam_anneal) == (4, 20_000, k.lam, k.lam_anneal)
    gc = DynamicsConfig.grid_cpu(n_batches=7)
    assert (gc.attn_out, gc.mixup_alpha, gc.penalty_every, gc.n_batches) == (32, 1.0, 4, 7)
    sched = LinearSchedule(10, 20, 1.0)
    assert [sched(t) for t in (0, 10, 15, 20, 30)] == [0.0, 0.0, 0.5, 1.0, 1.0]
    with pytest.raises(AgentConfigError, match="encoder_mlp\\[-1\\] == attn_out == post_attn_mlp\\[-1\\]"):
        DynamicsConfig(attn_out=64)
    with pytest.raises(AgentConfigError, match="lam must be finite and >= 0, got -1"):
        DynamicsConfig(lam=-1)
    assert DynamicsConfig.from_dict(k.to_dict()) == k
    before = {key: v for key, v in k.to_dict().items() if key != "penalty_every"}  # a checkpoint's, older
    assert DynamicsConfig.from_dict(before) == k
    with pytest.raises(AgentConfigError, match="unknown DynamicsConfig fields \\['bogus'\\]"):
        DynamicsConfig.from_dict({"bogus": 1})
