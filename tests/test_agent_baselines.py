"""The detection baselines: one interface, the masking and rollout facts each relies on."""

import numpy as np
import pytest
import torch
from agent_testlib import mixed_spec, random_batch, tiny_config

from elden_kitchen.agent.baselines import METHODS, PCMI, Attn, AttnMask, InputMask, make_method
from elden_kitchen.agent.errors import AgentConfigError
from elden_kitchen.agent.training import StepContext

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _method(name, spec=None, **cfg):
    spec = spec or mixed_spec()
    m = make_method(name, spec, tiny_config(**cfg), seed=0)
    obs, act, nxt = random_batch(spec, 64, seed=1)
    m.model.fit_normalization(obs, act, nxt)
    return m.eval()


@pytest.mark.parametrize("name", list(METHODS))
@pytest.mark.parametrize("action", ["discrete", "continuous"])
def test_every_method_scores_child_by_parent_per_member(name, action):
    spec = mixed_spec(4, 0) if action == "discrete" else mixed_spec(0, 3)
    m = _method(name, spec)
    obs, act, nxt = random_batch(spec, 9, seed=2)
    per = m.member_scores(obs, act, nxt)
    assert per.shape == (9, 2, 3, 4)
    s = m.scores(obs, act, nxt, chunk=4)
    assert s.shape == (9, 3, 4) and np.isfinite(s).all()
    assert np.allclose(s, per.mean(1).double().numpy(), atol=1e-6)  # pCMI: float32 NLL differences
    assert np.isfinite(m.threshold)


def test_unknown_methods_list_the_valid_ones():
    with pytest.raises(AgentConfigError, match="valid methods: elden, pcmi, attn, input_mask, attn_mask"):
        make_method("cdl", mixed_spec())


def test_pcmi_dropping_a_token_removes_it_and_scores_the_likelihood_ratio():
    m = _method("pcmi")
    assert isinstance(m, PCMI)
    obs, act, nxt = random_batch(mixed_spec(), 5, seed=3)
    model = m.model
    x = model.encode(obs, act)
    e, n, t = 2, 3, 4
    keep = torch.ones(e, 5, n, t)
    keep[..., 2] = 0.0  # drop factor c everywhere
    base = model(x, **m._masks(keep)).raw
    x2 = x.clone()
    x2[:, 2] = torch.tensor([0.0, 1.0, 0.0, 0.0]) - x2[:, 2]  # change factor c's input
    assert torch.allclose(model(x2, **m._masks(keep)).raw, base, atol=1e-6)  # truly without c
    assert not torch.allclose(model(x2).raw, model(x).raw)  # with c it matters
    tg = model.targets(obs, nxt)
    full = model.nll(model(x).raw, tg)
    without = model.nll(base, tg)
    cmi = m.member_scores(obs, act, nxt)  # (B, E, N, T)
    assert torch.allclose(cmi[..., 2], (without - full).permute(1, 0, 2), atol=1e-5)
    with pytest.raises(AgentConfigError, match="need next_obs"):
        m.scores(obs, act)


def test_attention_rollout_rows_are_distributions():
    m = _method("attn", n_self_attn=2)
    assert isinstance(m, Attn)
    obs, act, _ = random_batch(mixed_spec(), 6)
    s = m.member_scores(obs, act)
    assert (s >= 0).all()
    assert torch.allclose(s.sum(-1), torch.ones(6, 2, 3), atol=1e-5)


def test_input_mask_scores_are_probabilities_and_training_reaches_the_mask():
    m = _method("input_mask", lam_anneal=(0.0, 0.0))
    assert isinstance(m, InputMask)
    obs, act, nxt = random_batch(mixed_spec(), 8)
    s = m.member_scores(obs, act)
    assert ((s > 0) & (s <= 1)).all()
    assert (s[:, :, [0, 1, 2], [0, 1, 2]] == 1).all()  # own token never masked
    model = m.model
    x = model.encode(obs, act)[None].expand(2, -1, -1, -1)
    ctx = StepContext(5, 10, np.random.default_rng(0), torch.Generator().manual_seed(0))
    loss, stats = m.loss(x, model.targets(obs, nxt), ctx)
    loss.backward()
    assert m.mask_net.w.grad is not None and m.mask_net.w.grad.abs().sum() > 0  # straight-through
    assert stats["mask"] > 0


def test_attention_mask_kernel_is_symmetric_with_a_learned_bandwidth():
    m = _method("attn_mask")
    assert isinstance(m, AttnMask)
    obs, act, nxt = random_batch(mixed_spec(), 4)
    model = m.model
    g = model.net.features(model.per_channel(model.encode(obs, act), 2, 3))
    k = m._kernel(g)
    assert torch.allclose(k, k.transpose(-1, -2)) and torch.allclose(
        k.diagonal(dim1=-2, dim2=-1), torch.ones(1)
    )
    assert ((k > 0) & (k <= 1 + 1e-6)).all()
    x = model.encode(obs, act)[None].expand(2, -1, -1, -1)
    ctx = StepContext(0, 10, np.random.default_rng(0), torch.Generator().manual_seed(0))
    loss, _ = m.loss(x, model.targets(obs, nxt), ctx)
    loss.backward()
    assert m.log_bw.grad is not None and m.log_bw.grad.abs().sum() > 0
    s = m.member_scores(obs, act)
    assert (s[:, :, [0, 1, 2], [0, 1, 2]] == 1).all()
