"""Graph cost of ELDEN vs pCMI, and dynamics training throughput, measured in one run.

    python benchmarks/graph_cost.py                      # kitchen-shaped spec, Table 2 Kitchen model
    python benchmarks/graph_cost.py --spec synthetic     # the agent's synthetic system
    python benchmarks/graph_cost.py --env elden_kitchen/Kitchen-v0   # a real env's spec

For the same batch of transitions, ELDEN's graph (one forward and one batched backward over the
output slots) and pCMI's (one forward per dropped input token plus the full model, N+2 in all)
are timed on the same model size, in turns; graphs per second = batch / median time. Training throughput
is one ELDEN step (one batch per member) with the penalty on and off; samples/s counts every
member's batch (steps/s x E x batch size).
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import torch

from elden_kitchen.agent.baselines import PCMI
from elden_kitchen.agent.config import DynamicsConfig
from elden_kitchen.agent.data import TransitionDataset
from elden_kitchen.agent.graph import dependency_scores, score_variant
from elden_kitchen.agent.method import Elden
from elden_kitchen.agent.spec import FactorView, SpecView, VariableView
from elden_kitchen.agent.synthetic import random_transitions, synthetic_spec
from elden_kitchen.agent.training import EncodedData, Trainer


def kitchen_shaped_spec() -> SpecView:
    """The Kitchen factor layout of DESIGN.md (7 factors, 9 skills) for timing before the env exists."""
    c = lambda n, s=1: VariableView(n, s, "continuous", 0)  # noqa: E731
    return SpecView(
        (
            FactorView("eef", (c("pos", 3),)),
            FactorView("gripper", (c("opening"),)),
            FactorView("butter", (c("pos", 3), c("quat", 4), c("melt"))),
            FactorView("meatball", (c("pos", 3), c("cook"), VariableView("status", 1, "categorical", 3))),
            FactorView("pot", (c("pos", 3), c("quat", 4))),
            FactorView("stove", (c("pos", 3), c("heat"), VariableView("on", 1, "categorical", 2))),
            FactorView("switch", (c("pos", 3), c("angle"))),
        ),
        action_n=9,
        action_size=0,
    )


def _median_seconds(fn, repeats: int) -> float:
    fn()  # warm-up
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def _interleaved_median_seconds(fns, repeats: int) -> list[float]:
    """Median time of each fn, timed in turns (a, b, a, b, ...) so that load from other jobs on a
    shared machine falls on both alike."""
    for fn in fns:
        fn()  # warm-up
    times: list[list[float]] = [[] for _ in fns]
    for _ in range(repeats):
        for i, fn in enumerate(fns):
            t0 = time.perf_counter()
            fn()
            times[i].append(time.perf_counter() - t0)
    return [statistics.median(t) for t in times]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--spec", choices=["kitchen", "synthetic"], default="kitchen")
    p.add_argument("--env", default=None, help="read the spec of this registered env id instead")
    p.add_argument("--preset", choices=["kitchen", "grid"], default="kitchen")
    p.add_argument("--batch", type=int, default=128, help="transitions per graph batch")
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--train-steps", type=int, default=20)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--device", default="cpu")
    p.add_argument("--width", type=int, default=0, help="layer width instead of the preset's (0 = preset)")
    p.add_argument(
        "--scores",
        nargs="+",
        default=["jacobian", "jacobian:top2", "probe:1", "probe:1:top2", "probe:2:top2"],
        help="ELDEN graph scores to time: jacobian[:topK] or probe:P[:topK]",
    )
    a = p.parse_args(argv)
    torch.set_num_threads(a.threads)

    if a.env:
        import gymnasium as gym

        import elden_kitchen  # noqa: F401

        spec = SpecView.of(gym.make(a.env).unwrapped.factor_spec)
        name = a.env
    elif a.spec == "synthetic":
        spec, name = synthetic_spec(), "synthetic"
    else:
        spec, name = kitchen_shaped_spec(), "kitchen-shaped spec"
    cfg = (DynamicsConfig.grid() if a.preset == "grid" else DynamicsConfig()).replace(device=a.device)
    if a.width:
        w = a.width
        cfg = cfg.replace(encoder_mlp=(w, w), attn_dim=w // 4, attn_out=w, post_attn_mlp=(w, w))
    obs, act, nxt = random_transitions(spec, max(a.batch, 256), noise=0.05)
    elden = Elden(spec, cfg, seed=0)
    pcmi = PCMI(spec, cfg, seed=0)
    for m in (elden, pcmi):
        m.model.fit_normalization(obs, act, nxt)
        m.eval()
    o, ac, nx = obs[: a.batch], act[: a.batch], nxt[: a.batch]

    def sync() -> None:
        if a.device.startswith("cuda"):
            torch.cuda.synchronize()

    variants = {name: score_variant(name) for name in a.scores}

    def elden_fn(kw: dict[str, object]):
        def run() -> None:
            dependency_scores(
                elden.model, o, ac, score=kw["graph_score"], top=kw["graph_top_classes"],
                probes=kw.get("graph_probes", 1),
            )  # fmt: skip
            sync()

        return run

    *t_variants, t_pcmi = _interleaved_median_seconds(
        [*(elden_fn(kw) for kw in variants.values()), lambda: (pcmi.member_scores(o, ac, nx), sync())],
        a.repeats,
    )

    n = spec.n_factors
    ds = TransitionDataset.from_arrays(
        spec, obs, act, nxt, np.zeros((len(obs), n, n + 1), bool), np.arange(len(obs))
    )
    data = EncodedData.of(elden.model, ds)
    e, b = cfg.ensemble_size, cfg.batch_size
    rng = np.random.default_rng(0)
    rates = {}
    for label, lam in (("penalty on", cfg.lam), ("penalty off", 0.0)):
        m = Elden(spec, cfg.replace(lam=lam, lam_anneal=(0.0, 0.0)), seed=0)
        m.model.load_state_dict(elden.model.state_dict())
        tr = Trainer(m, seed=0, n_batches=a.train_steps)

        def steps(tr=tr) -> None:
            for _ in range(a.train_steps):
                tr.step(*data.batch(torch.as_tensor(rng.integers(0, len(data), (e, b)), device=a.device)))
            sync()

        rates[label] = a.train_steps / _median_seconds(steps, max(1, a.repeats // 2))

    params = sum(p.numel() for p in elden.model.parameters())
    print(
        f"spec: {name} (N={n} factors, {spec.flat_size} state slots, action "
        f"{'discrete ' + str(spec.action_n) if spec.action_n else 'continuous ' + str(spec.action_size)})"
    )
    print(
        f"model: {a.preset} preset, E={e}, {params / 1e6:.2f} M parameters, device {a.device}, "
        f"torch threads {a.threads}"
    )
    print(
        f"graph batch {a.batch}: pCMI {t_pcmi * 1e3:.1f} ms ({a.batch / t_pcmi:,.0f} graphs/s, "
        f"{n + 2} forward passes); output slots of the largest child: {elden.model.layout.o_max}"
    )
    for name, t in zip(variants, t_variants):
        print(
            f"  ELDEN {name:<14} {t * 1e3:8.1f} ms ({a.batch / t:8,.0f} graphs/s)   "
            f"graph cost ratio pCMI / ELDEN: {t_pcmi / t:.2f}"
        )
    for label, r in rates.items():
        print(f"training ({label}): {r:.1f} steps/s = {r * e * b:,.0f} samples/s (E={e} x batch {b})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
