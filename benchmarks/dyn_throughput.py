"""Dynamics-model training throughput (samples/s on one core) and its levers, as ratios in one run.

    python benchmarks/dyn_throughput.py                   # every group below
    python benchmarks/dyn_throughput.py --groups kitchen-detection --steps 4 --repeats 3
    python benchmarks/dyn_throughput.py --profile kitchen-detection   # one step, by part

Groups, each against its own first row (today's configuration; `exploration` per env):
- `kitchen-detection`: eval-detection's Kitchen-v0 model (Table 2 Kitchen, width 128), then the
  levers: the penalty every 4th step (`penalty_every`), a fused Adam, the CPU preset (width 32,
  `DynamicsConfig.kitchen_cpu()`), two torch threads;
- `grid-detection`: the Thawing-v0 model (Table 2 grid column, width 64, mixup), the same levers and
  `DynamicsConfig.grid_cpu()`;
- `exploration`: an exploration run's `DynamicsLearner.update` on Kitchen-v0 and Thawing-v0 (width
  32, per-channel prioritized batches and the replay's priorities included): session 3's update (the
  penalty every update, a second forward for the priorities, foreach Adam), session 4's (the penalty
  every 4th update), today's (priorities from the update's own forward, fused Adam), and today's with
  4x larger batches (4x fewer updates at the same sample count).

`--memory both` (the default) runs every row twice, each time alone in a spawned process (so no other
row's allocations tune glibc's adaptive thresholds for it), timed in turns with each other: one with
glibc's malloc defaults (`ELDEN_KITCHEN_KEEP_FREED_MEMORY=0`, how every figure before
session 13 was taken) and one keeping freed memory (`agent.memory`, the package's default since); "x
today" is against the group's first row under glibc's defaults in both. `--memory kept` / `default`
times one of them in this process.

Every row trains on the same random transitions of the env's own factor spec (`synthetic.
random_transitions`, so cost, not fit, is measured) from the same initial weights, with the penalty on
from the first step. Rows are timed in turns (a, b, c, a, b, c, ...) so that load from other jobs falls
on all alike; samples/s = E x batch x steps / median time. Only the ratios within one run mean
anything on a shared machine.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial
from typing import Any

import numpy as np
import torch

from elden_kitchen.agent.config import DynamicsConfig
from elden_kitchen.agent.data import TransitionDataset
from elden_kitchen.agent.memory import ENV_VAR, keep_freed_memory
from elden_kitchen.agent.method import Elden, nll_total
from elden_kitchen.agent.spec import SpecView
from elden_kitchen.agent.synthetic import random_transitions
from elden_kitchen.agent.training import EncodedData, Trainer, jacobian_penalty

GROUPS = ("kitchen-detection", "grid-detection", "exploration")


def env_spec(env_id: str) -> SpecView:
    import gymnasium as gym

    import elden_kitchen  # noqa: F401  (registers the envs)

    env = gym.make(env_id)
    try:
        return SpecView.of(env.unwrapped.factor_spec)  # type: ignore[attr-defined]
    finally:
        env.close()


@dataclass
class Row:
    """One configuration: `step()` runs `updates` updates of `samples` transitions each."""

    label: str
    step: Callable[[], None]
    samples: int
    updates: int
    threads: int = 1
    precision: str = "highest"
    times: list[float] = field(default_factory=list)
    head: bool = False  # the rows after it, to the next head, are ratios to it (else to the group's first)


def fitted_trainer(spec: SpecView, cfg: DynamicsConfig, n: int) -> tuple[Elden, EncodedData, Trainer]:
    """ELDEN with the penalty on from the first step, normalized on and encoding n random transitions."""
    obs, act, nxt = random_transitions(spec, n, noise=0.05, seed=0)
    m = Elden(spec, cfg.replace(lam_anneal=(0.0, 0.0)), seed=0)
    m.model.fit_normalization(obs, act, nxt)
    f = spec.n_factors
    ds = TransitionDataset.from_arrays(
        spec, obs, act, nxt, np.zeros((len(obs), f, f + 1), bool), np.arange(len(obs))
    )
    return m, EncodedData.of(m.model, ds), Trainer(m, seed=0, n_batches=10**6)


def detection_row(
    label: str,
    spec: SpecView,
    cfg: DynamicsConfig,
    steps: int,
    fused_adam: bool = False,
    threads: int = 1,
) -> Row:
    m, data, tr = fitted_trainer(spec, cfg, 2048)
    if fused_adam:
        tr.opt = torch.optim.Adam(tr.params, lr=cfg.lr, fused=True)
    rng = np.random.default_rng(0)
    e, b = cfg.ensemble_size, cfg.batch_size
    m.train()

    def run() -> None:
        for _ in range(steps):
            tr.step(*data.batch(torch.as_tensor(rng.integers(0, len(data), (e, b)))))

    return Row(label, run, e * b, steps, threads)


def exploration_row(
    label: str,
    env_id: str,
    steps: int,
    batch: int = 32,
    penalty_every: int = 1,
    per_priority: str = "step",
    fused_adam: bool = True,
) -> Row:
    from elden_kitchen.agent.explore.config import TrainConfig
    from elden_kitchen.agent.explore.learner import DynamicsLearner

    spec = env_spec(env_id)
    cfg = TrainConfig(
        env=env_id, method="elden", warmup_steps=2048, pretrain_updates=0, dyn_batch=batch,
        per_priority=per_priority,  # type: ignore[arg-type]
    )  # fmt: skip
    learner = DynamicsLearner(spec, cfg)
    learner.method.config = learner.method.config.replace(penalty_every=penalty_every, lam_anneal=(0.0, 0.0))
    if not fused_adam:  # torch's default (foreach) Adam, as before the Trainer used the fused one
        tr = learner.trainer
        tr.opt = torch.optim.Adam(tr.params, lr=tr.config.lr, fused=False)
    obs, act, nxt = random_transitions(spec, 2048, noise=0.05, seed=0)
    learner.add(obs, act, nxt)
    return Row(
        label, lambda: learner.update(steps), cfg.ensemble * batch, steps, head=not label.startswith(" ")
    )


def build(group: str, steps: int) -> list[Row]:
    return [make() for make in row_makers(group, steps)]


def row_makers(group: str, steps: int) -> list[Callable[[], Row]]:
    """The group's rows, each to be built when called (one row alone in a process: `--memory both`)."""
    if group == "kitchen-detection":
        spec = env_spec("elden_kitchen/Kitchen-v0")
        k = DynamicsConfig.kitchen()
        return [
            partial(detection_row, "Table 2 Kitchen, width 128 (today)", spec, k, steps),
            partial(detection_row, "  penalty every 4th step", spec, k.replace(penalty_every=4), steps),
            partial(detection_row, "  fused Adam", spec, k, steps, fused_adam=True),
            partial(
                detection_row,
                "kitchen_cpu(): width 32, penalty every 4th",
                spec,
                DynamicsConfig.kitchen_cpu(),
                steps,
            ),
            partial(
                detection_row,
                "  width 32, penalty every step",
                spec,
                DynamicsConfig.kitchen_cpu(penalty_every=1),
                steps,
            ),
            partial(
                detection_row, "  width 128, 2 torch threads", spec, k, steps, threads=2
            ),  # last: OpenMP spins
        ]
    if group == "grid-detection":
        spec = env_spec("elden_kitchen/Thawing-v0")
        g = DynamicsConfig.grid()
        return [
            partial(detection_row, "Table 2 grid, width 64 (today)", spec, g, steps),
            partial(detection_row, "  penalty every 4th step", spec, g.replace(penalty_every=4), steps),
            partial(
                detection_row,
                "grid_cpu(): width 32, penalty every 4th",
                spec,
                DynamicsConfig.grid_cpu(),
                steps,
            ),
        ]
    if group == "exploration":
        rows: list[Callable[[], Row]] = []
        for env in ("elden_kitchen/Kitchen-v0", "elden_kitchen/Thawing-v0"):
            name = env.split("/")[1]
            rows += [
                partial(exploration_row,
                    f"{name} learner, width 32, batch 32 (session 3)", env, steps, per_priority="after",
                    fused_adam=False,
                ),
                partial(exploration_row,
                    "  penalty every 4th update (session 4)", env, steps, penalty_every=4,
                    per_priority="after", fused_adam=False,
                ),
                partial(exploration_row,
                    "  + priorities from the update's forward, fused Adam (today)", env, steps, penalty_every=4
                ),
                partial(exploration_row,
                    "  today, batch 128, 4x fewer updates", env, max(1, steps // 4), batch=128, penalty_every=4
                ),
            ]  # fmt: skip
        return rows
    raise SystemExit(f"unknown group {group!r}; valid: {', '.join(GROUPS)}")


def _run_row(r: Row) -> float:
    """One timed call of the row under its own thread count and matmul precision [s]."""
    torch.set_num_threads(r.threads)
    torch.set_float32_matmul_precision(r.precision)
    t0 = time.perf_counter()
    r.step()
    return time.perf_counter() - t0


def _row_server(conn: Any, group: str, steps: int, k: int, keep: bool) -> None:
    """A spawned process's side of `--memory both`: build row k of the group alone (after choosing
    the malloc settings: no other row's allocations tune glibc's adaptive thresholds here), warm it
    up, then time it once per message until None."""
    os.environ[ENV_VAR] = "1" if keep else "0"  # read by the first Trainer
    r = row_makers(group, steps)[k]()
    _run_row(r)
    conn.send((r.label, r.samples, r.updates, r.head))
    while conn.recv() is not None:
        conn.send(_run_row(r))


def time_both_memories(group: str, steps: int, repeats: int) -> tuple[list[Row], list[Row]]:
    """The group's rows under glibc's defaults and with freed memory kept, each row under each setting
    in a spawned process of its own; every turn times row k under one setting, then the other."""
    ctx = mp.get_context("spawn")
    n = len(row_makers(group, steps))
    conns: dict[tuple[int, bool], Any] = {}
    procs = []
    for k in range(n):
        for keep in (False, True):
            here, there = ctx.Pipe()
            proc = ctx.Process(target=_row_server, args=(there, group, steps, k, keep), daemon=True)
            proc.start()
            conns[k, keep] = here
            procs.append(proc)
    try:
        sets: tuple[list[Row], list[Row]] = ([], [])
        for k in range(n):
            for keep in (False, True):
                label, samples, updates, head = conns[k, keep].recv()
                sets[keep].append(Row(label, lambda: None, samples, updates, head=head))
        for _ in range(repeats):
            for k in range(n):
                for keep in (False, True):
                    conns[k, keep].send(True)
                    sets[keep][k].times.append(conns[k, keep].recv())
        return sets
    finally:
        for c in conns.values():
            c.send(None)
        for proc in procs:
            proc.join(timeout=30)


def time_in_turns(rows: list[Row], repeats: int) -> None:
    for r in rows:  # warm-up
        _run_row(r)
    for _ in range(repeats):
        for r in rows:
            r.times.append(_run_row(r))
    torch.set_num_threads(1)
    torch.set_float32_matmul_precision("highest")


def profile(group: str, repeats: int) -> None:
    """One training step of the group's first model split into its parts (median ms)."""
    spec = env_spec("elden_kitchen/Thawing-v0" if group == "grid-detection" else "elden_kitchen/Kitchen-v0")
    cfg = DynamicsConfig.grid() if group == "grid-detection" else DynamicsConfig.kitchen()
    if group == "exploration":
        cfg = cfg.replace(encoder_mlp=(32, 32), attn_dim=8, attn_out=32, post_attn_mlp=(32, 32))
    m, data, tr = fitted_trainer(spec, cfg, 512)
    x, t = data.batch(
        torch.as_tensor(np.random.default_rng(0).integers(0, len(data), (cfg.ensemble_size, cfg.batch_size)))
    )
    pb = cfg.penalty_batch

    def forward() -> Any:
        return nll_total(m.model.nll(m.model(x).raw, t))

    parts: dict[str, Callable[[], Any]] = {
        "forward + NLL": forward,
        "forward + NLL + backward": lambda: forward().backward(),
        f"penalty on {pb} samples (forward + create_graph grad)": lambda: jacobian_penalty(
            m.model, x[:, :pb], tr.gen
        ),
        "penalty + its backward": lambda: jacobian_penalty(m.model, x[:, :pb], tr.gen)[0].backward(),
        "clip + Adam step": lambda: (torch.nn.utils.clip_grad_norm_(tr.params, 10.0), tr.opt.step()),
        "whole step (Trainer.step)": lambda: tr.step(x, t),
    }
    for f in parts.values():
        f()
    times: dict[str, list[float]] = {k: [] for k in parts}
    for _ in range(repeats):
        for k, f in parts.items():
            t0 = time.perf_counter()
            f()
            times[k].append(time.perf_counter() - t0)
    params = sum(p.numel() for p in m.parameters())
    print(
        f"{group}: E={cfg.ensemble_size}, batch {cfg.batch_size}, width {cfg.attn_out}, {params / 1e6:.2f} M parameters"
    )
    for k, v in times.items():
        print(f"  {k:<55} {1e3 * statistics.median(v):8.1f} ms")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--groups", nargs="+", default=list(GROUPS), choices=GROUPS)
    p.add_argument("--steps", type=int, default=8, help="updates per timed call (per row)")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument(
        "--profile", choices=GROUPS, default=None, help="split one step of a group's model into parts"
    )
    p.add_argument(
        "--memory",
        choices=("both", "kept", "default"),
        default="both",
        help="glibc malloc settings: both (each row alone in a process per setting, in turns), kept "
        "(agent.memory) or default (one process)",
    )
    a = p.parse_args(argv)
    torch.set_num_threads(1)
    if a.profile:
        profile(a.profile, max(a.repeats, 5))
        return 0
    for group in a.groups:
        if a.memory == "both":
            default, kept = time_both_memories(group, a.steps, a.repeats)
            sets = {"glibc defaults": default, "freed memory kept": kept}
            where = "in turns, each row alone in a process per setting"
        else:
            os.environ[ENV_VAR] = "1" if a.memory == "kept" else "0"
            rows = build(group, a.steps)
            time_in_turns(rows, a.repeats)
            sets = {"freed memory kept" if keep_freed_memory() else "glibc defaults": rows}
            where = "in turns"
        print(f"\n{group} ({a.steps} updates per call, {a.repeats} calls {where}, median)")
        print(f"  {'configuration':<52} {'ms/update':>10} {'samples/s':>10} {'x today':>8}")
        first = next(iter(sets.values()))
        for name, rows in sets.items():
            print(f"  [{name}]")
            base = None
            for r, r0 in zip(rows, first):
                t = statistics.median(r.times)
                rate = r.samples * r.updates / t
                if r.head or base is None:  # the head's rate in the first set (glibc's defaults)
                    base = r0.samples * r0.updates / statistics.median(r0.times)
                print(f"  {r.label:<52} {1e3 * t / r.updates:10.1f} {rate:10,.0f} {rate / base:8.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
