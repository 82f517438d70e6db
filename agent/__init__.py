"""elden_kitchen.agent: ELDEN (exploration via local dependencies) for any factored Gymnasium env.

This layer never imports `elden_kitchen`: it reads a factor spec through the protocol in `spec.py`
and takes env ids or factories and datasets as arrays.

- `FactorSpecLike` is what the agent reads of an env's factor spec (`SpecView` copies one, or its
  dict form); `TransitionDataset` holds transitions with their local-dependency labels
  (`agent.collect.collect` gathers one from a registered env's scripted policy);
- `EnsembleDynamics` is the per-factor attention dynamics ensemble (`DynamicsConfig`); `Elden` scores
  its local dependency graph (`dependency_graph`); the detection baselines `PCMI`, `Attn`,
  `InputMask`, `AttnMask` share its code paths (`make_method`, by name: `DETECTION_METHODS`);
- `run_detection` trains each method on one dataset and evaluates it against the ground truth
  (`DetectionConfig`, `DetectionResult`, `evaluate_detection`, `DetectionMetrics`);
- exploration (PPO with ELDEN's intrinsic reward and its baselines) is `agent.explore`
  (`TrainConfig`, `agent.explore.train.train`);
- `SyntheticPushEnv` is a known-answer factored system for checks; `AgentError` is the root of the
  agent's exceptions.

Names from torch-backed modules load on first use, so `import elden_kitchen.agent` (and the product's
factor spec, which reads `agent.spec`) stays torch-free.
"""

from __future__ import annotations

import importlib
from typing import Any

from .config import DETECTION_METHODS, BaselineConfig, DynamicsConfig
from .errors import AgentConfigError, AgentError, DatasetError, MissingAgentDependencyError
from .spec import FactorSizes, FactorSpecLike, SpecView

_LAZY: dict[str, str] = {
    "EnsembleDynamics": "model",
    "DetectionMethod": "method",
    "Elden": "method",
    "PCMI": "baselines",
    "Attn": "baselines",
    "InputMask": "baselines",
    "AttnMask": "baselines",
    "make_method": "baselines",
    "dependency_graph": "graph",
    "DetectionConfig": "detection",
    "DetectionResult": "detection",
    "run_detection": "detection",
    "DetectionMetrics": "metrics",
    "evaluate_detection": "metrics",
    "roc_curve": "metrics",
    "TransitionDataset": "data",
    "SyntheticConfig": "synthetic",
    "SyntheticPushEnv": "synthetic",
    "make_synthetic_dataset": "synthetic",
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        value = getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(__all__)


__all__ = [
    "DETECTION_METHODS",
    "PCMI",
    "AgentConfigError",
    "AgentError",
    "Attn",
    "AttnMask",
    "BaselineConfig",
    "DatasetError",
    "DetectionConfig",
    "DetectionMethod",
    "DetectionMetrics",
    "DetectionResult",
    "DynamicsConfig",
    "Elden",
    "EnsembleDynamics",
    "FactorSizes",
    "FactorSpecLike",
    "InputMask",
    "MissingAgentDependencyError",
    "SpecView",
    "SyntheticConfig",
    "SyntheticPushEnv",
    "TransitionDataset",
    "dependency_graph",
    "evaluate_detection",
    "make_method",
    "make_synthetic_dataset",
    "roc_curve",
    "run_detection",
]
