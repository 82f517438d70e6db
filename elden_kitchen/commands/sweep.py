"""`elden-kitchen sweep`: methods x seeds on Ray, then one comparison table and plot.

    elden-kitchen sweep --env elden_kitchen/Thawing-v0 --methods elden curiosity none --seeds 0 1 --steps 40000

Every `train` option except --method, --seed, --out and --progress applies to all runs. Runs go to
<out>/<method>/seed<S>; the sweep folder gets comparison.csv, comparison.md, curves.csv, curves.png
and runs.json. A local Ray instance with --num-cpus CPUs (one per run) by default; --address joins
a cluster. Needs the [sweep] extra (ray).
"""

from __future__ import annotations

import dataclasses
import typing
from dataclasses import field
from pathlib import Path
from typing import Any

from ..agent.explore.config import METHODS, TrainConfig
from ..errors import ConfigError, require
from .checks import check_output_folder, check_seed, check_unique
from .train import (
    DEFAULT_ENV,
    SETUP_MODULES,
    agent_errors_as_config_errors,
    check_env,
    default_ground_truth,
    rounding_note,
)

_PER_RUN = ("method", "seed", "out", "progress")


def _sweep_fields() -> list[tuple[str, Any, Any]]:
    own: list[tuple[str, Any, Any]] = [
        ("methods", tuple[str, ...], field(default=("elden", "curiosity", "none"),
            metadata={"help": f"methods to compare ({', '.join(METHODS)})"})),
        ("seeds", tuple[int, ...], field(default=(0, 1), metadata={"help": "seeds, one run per method and seed"})),
        ("out", str, field(default="", metadata={"help": "sweep folder (default: sweeps/<env name>)"})),
        ("address", str, field(default="", metadata={"help": "Ray cluster address (default: a local instance)"})),
        ("num_cpus", int, field(default=2, metadata={"help": "CPUs of the local Ray instance (runs in parallel)"})),
        ("progress", bool, field(default=True, metadata={"help": "show a progress bar over runs"})),
    ]  # fmt: skip
    hints = typing.get_type_hints(TrainConfig)
    inherited: list[tuple[str, Any, Any]] = []
    for f in dataclasses.fields(TrainConfig):
        if f.name in _PER_RUN:
            continue
        if f.name == "ground_truth":  # as train's: off for the kitchen envs, whose labels cost time
            meta = {"help": "make the envs with their ground-truth labels, which training never reads "
                    "(default: off for the kitchen envs, on for the grid worlds)"}  # fmt: skip
            inherited.append((f.name, bool | None, field(default=None, metadata=meta)))
            continue
        default = DEFAULT_ENV if f.name == "env" else f.default
        inherited.append((f.name, hints[f.name], field(default=default, metadata=f.metadata)))
    return own + inherited


def _post_init(self: Any) -> None:
    bad = [m for m in self.methods if m not in METHODS]
    if bad or not self.methods:
        raise ConfigError(f"unknown methods {bad or '(none)'}; valid methods: {', '.join(METHODS)}")
    if not self.seeds:
        raise ConfigError("--seeds needs at least one seed")
    check_unique(self.methods, "--methods")
    check_unique(self.seeds, "--seeds")
    for s in self.seeds:
        check_seed(s, "--seeds")
    if self.out:
        check_output_folder(self.out)
    if self.num_cpus < 1:
        raise ConfigError(f"--num-cpus must be >= 1, got {self.num_cpus}")
    self.base()  # validates the shared train options


def _base(self: Any) -> TrainConfig:
    kw = {f.name: getattr(self, f.name) for f in dataclasses.fields(TrainConfig) if f.name not in _PER_RUN}
    if kw["ground_truth"] is None:  # a new run's default; resumed runs keep their own (run_ground_truth)
        kw["ground_truth"] = default_ground_truth(self.env, Path(), resume=False)
    return agent_errors_as_config_errors(TrainConfig)(method=self.methods[0], **kw)


def run_ground_truth(config: TrainConfig) -> TrainConfig:
    """One run of a sweep given no --ground-truth: `train`'s default for its folder (a resumed run
    keeps the value it was saved with, so its config matches its checkpoint)."""
    return config.replace(ground_truth=default_ground_truth(config.env, Path(config.out), config.resume))


Config = dataclasses.make_dataclass(
    "Config",
    _sweep_fields(),
    frozen=True,
    namespace={"__post_init__": _post_init, "base": _base, "__module__": __name__,
               "__doc__": "Methods x seeds of `train` on Ray (see the module docstring)."},
)  # fmt: skip


def run(config: Any) -> int:
    require("ray", "sweep", "elden-kitchen sweep")
    require("stable_baselines3", "agent", "elden-kitchen sweep")
    check_env(config.env)
    from ..agent.explore.sweep import run_sweep

    out = config.out or f"sweeps/{config.env.split('/')[-1]}"
    check_output_folder(out)
    note = rounding_note(config.base())
    if note:
        print(note)
    result = agent_errors_as_config_errors(run_sweep)(
        config.base(), config.methods, config.seeds, out, config.address or None, config.num_cpus,
        SETUP_MODULES, config.progress, per_run=run_ground_truth if config.ground_truth is None else None,
    )  # fmt: skip
    failed = [r for r in result.runs if r["status"] != "ok"]
    for r in failed:
        print(f"{r['method']} seed {r['seed']}: {r['status']}")
    print((result.out / "comparison.md").read_text() if result.table else "no run finished")
    print(f"sweep folder: {result.out}")
    return 1 if failed else 0
