"""The configuration of an exploration run: env, method, PPO, the online dynamics model, bookkeeping.

One flat frozen dataclass, so the `elden-kitchen train` flags are its fields and `--help` is their
metadata. Defaults follow the seed's Table 4 where they fit a 2-core CPU; where they differ:

| field | here | Table 4 / original | why |
|---|---|---|---|
| `n_envs` x `n_steps` | 8 x 100 | Kitchen 80 x 100, Thawing 20 x 60 | 2 cores step envs one after the other; 800 steps per rollout keeps one Kitchen episode per env per rollout |
| `gamma` | 0.99 | 1 | SB3 bootstraps time-outs from the value of the last observation (the original treated them as terminal and put the step count in the observation); undiscounted bootstrapping is an infinite sum |
| `dyn_lr` | 3e-4 | 1e-5 | runs here make 10^3-10^4 dynamics updates, not ~10^6; 1e-5 would leave the model untrained (Table 2's detection rate is 3e-4) |
| `dyn_width` | 32 | 64 (grid worlds), 128 (Kitchen) | ELDEN's reward needs the ensemble's full input Jacobian for every transition: ~8 ms per transition at width 32, ~17 ms at 64 on one core |
| `warmup_steps` | 2 000 | 20 000 | scaled with the budget: about 5 % of a 40k-step run |
| `threshold` | `density`: ε follows the scores so that the graph keeps `target_density` of its off-diagonal entries | fixed ε = 3e-4 | the score's scale drifts ~25x while the model trains (science audit, §1 row 4), so no fixed ε is right for long; the rule reads only the model's own scores, never ground truth |
| `categorical_output` | `prob` | the loss | our graph differentiates the prediction (`agent/graph.py`), not the loss; with log p, classes the model rules out give spurious scores of ~5 against 0.03-0.16 for true edges (audit §2.2) |
| `policy_obs` | `features`: normalized, hand-relative positions, held/touched flags, time | the same (the original's policy keys) | raw world coordinates hide "the hand is at X" in 2 cm of a 3.5 m range |
| `graph_score` | `probe:1:top2`: one random-sign projection per output, the 2 likeliest classes of each categorical output | the exact input Jacobian | one backward instead of one per output slot; the same Thawing detection ROC AUC on the same model (0.775 vs 0.777, docs/results); `jacobian` stays selectable |
| `reward_at` | `rollout`: the whole rollout scored in one batch at its end, added to SB3's rollout buffer | every step | per-call overhead dominates a score at 8 transitions: the reward's cost per step falls ~2.5x (`benchmarks/train_step.py`) |
| `dyn_penalty_every` | 4: the partial-derivative penalty on every 4th update, weighted 4x | every update | the same expected gradient for a quarter of the double backwards |
| `per_priority` | `step`: each sample's own NLL in the update's forward (the weights before the step, as PER takes the errors its update computes); with mixup, mixup's lam folded to max(lam, 1 - lam) so each mixed sample is at least half its own, and its own targets there give its loss | a second forward after the step (`after`, selectable; runs saved before the field resume only with it) | the second forward was ~20 % of an update; on a rare-event test both single out the rare transition (`tests/test_explore_replay.py`) |
| `intrinsic_coef` | 0.1 | 1 | the original averages its graph variance over 35 x 36 variable-level entries, most of them static fixtures that are never uncertain; our factor-level graph has no such dilution. At 1 ELDEN fell below PPO alone on Thawing-v0 (eval success 0.73 +- 0.14 vs 0.98, 3 seeds, 30k steps) and on Kitchen-v0 `pot_on_stove` (0.05 +- 0.02 vs 0.53, 2 seeds, 24k); at 0.1: 0.99 +- 0.01 and 0.42 +- 0.05 (docs/results, `thawing_coef0.1/`, `kitchen_ladder_24k/`) |
| `intrinsic_centre` | on | off | success ends the episode; an uncentred bonus above 1 - gamma per step makes success the worse choice (`rewards.RunningCentre`) |

Everything else is Table 4 (lr 1e-4, batch 32, clip 0.1, tanh [128, 128], GAE 0.98, one dynamics
update per policy step, ensemble 5, PER alpha 0.5, mixup Beta(0.1, 0.1)
on categorical data) or SB3's default (10 epochs, value coefficient 0.5, grad norm 0.5).
"""

from __future__ import annotations

import dataclasses
import json
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from ..config import config_from_dict, score_variant
from ..errors import AgentConfigError

Method = Literal["elden", "curiosity", "disagreement", "cai", "none"]
"""The exploration methods (intrinsic rewards); the one list of their names, read by the CLI too."""
METHODS: tuple[str, ...] = typing.get_args(Method)

# Fields that may change when a run resumes: the budget, how it is watched, and how the work is spread
# (workers, overlap_updates: the results are the same either way). A new budget also
# moves the end of the partial-derivative penalty's annealing window (it is a fraction of the run's
# dynamics updates), so only an unchanged budget resumes bit for bit.
RESUMABLE_CHANGES = frozenset({"steps", "progress", "resume", "out", "workers", "overlap_updates"})


# Fields added after runs were first saved, with the value that reproduces a run saved before them
# (a config.json or checkpoint without the field: the behaviour then); their defaults may differ.
ADDED_FIELDS: dict[str, Any] = {
    "graph_score": "jacobian",
    "update_every": 1,
    "threshold": "fixed",
    "intrinsic_centre": False,
    "categorical_output": "log_prob",
    "target_density": 0.1,
    "reward_parents": "all",
    "reward_at": "step",
    "dyn_penalty_every": 1,
    "per_priority": "after",
    "env_kwargs": (),
    "ground_truth": True,
}


def parse_env_kwargs(pairs: tuple[str, ...] | list[str]) -> dict[str, Any]:
    """{KEY: VALUE} from KEY=VALUE strings (VALUE read as JSON: numbers, true/false, null, lists;
    anything that is not JSON stays a string), or AgentConfigError saying how to write one."""
    out: dict[str, Any] = {}
    for pair in pairs:
        key, sep, text = pair.partition("=")
        key = key.strip()
        if not sep or not key.isidentifier():
            raise AgentConfigError(
                f"env_kwargs entry {pair!r} is not KEY=VALUE with KEY a Python identifier; write e.g. "
                "task=butter_in_pot"
            )
        if key in out:
            raise AgentConfigError(f"env_kwargs gives {key!r} twice ({', '.join(pairs)}); give it once")
        try:
            out[key] = json.loads(text)
        except ValueError:
            out[key] = text
    return out


def run_name(env: str, env_kwargs: tuple[str, ...] | list[str] = ()) -> str:
    """The folder name of an env's runs: the id's last part and its KEY=VALUE arguments
    ("Kitchen-v0+task=pot_on_stove"), so a rung's runs stand apart from the full task's."""
    return (env.split("/")[-1] or "env") + "".join(f"+{pair}" for pair in env_kwargs)


def _help(text: str, **extra: Any) -> dict[str, Any]:
    return {"help": text, **extra}


@dataclass(frozen=True)
class TrainConfig:
    """One PPO run with an intrinsic reward, trained headless on CPU (see the module docstring)."""

    # --- the run -------------------------------------------------------------------------------
    env: str = field(default="", metadata=_help("registered Gymnasium id of a factored env"))
    env_kwargs: tuple[str, ...] = field(
        default=(),
        metadata=_help(
            "keyword arguments of the env, KEY=VALUE each (VALUE read as JSON, else a string), e.g. "
            "task=butter_in_pot for a rung of Kitchen-v0's task ladder; evaluate and record make the "
            "run's env the same way"
        ),
    )
    ground_truth: bool = field(
        default=True,
        metadata=_help(
            "make the envs with their ground-truth labels (info['local_dependencies']), which training "
            "never reads (only rollout hooks, e.g. --graph-rrd, do); False: the envs are made with "
            "labels='none' (the kitchen envs' argument: no dependency tracker, 0.92-0.98x the time per "
            "skill, the same trajectories) unless env_kwargs set labels or variable_level; an env "
            "without that argument refuses False. Fixed for a run: a resumed run continues its envs' "
            "episodes, labels and all"
        ),
    )
    method: Method = field(
        default="elden",
        metadata=_help(
            "intrinsic reward: elden (ensemble variance of the binary local dependency graph), curiosity "
            "(dynamics prediction error), disagreement (ensemble variance of predictions), cai (pCMI of the "
            "action), none (PPO alone)"
        ),
    )
    seed: int = field(default=0, metadata=_help("seed of PPO, the envs (env i gets seed + i) and the model"))
    steps: int = field(default=40_000, metadata=_help("total environment steps, over all envs"))
    out: str = field(default="", metadata=_help("run folder (default: runs/<env name>/<method>/seed<seed>)"))
    resume: bool = field(default=False, metadata=_help("continue the run in --out from its checkpoint"))
    checkpoint_every: int = field(
        default=8_000,
        metadata=_help("env steps between checkpoints, rounded up to whole rollouts (n_envs x n_steps)"),
    )
    progress: bool = field(default=True, metadata=_help("show a progress bar"))

    # --- PPO (stable-baselines3, stock) -------------------------------------------------------
    n_envs: int = field(default=8, metadata=_help("parallel envs"))
    workers: int = field(
        default=1,
        metadata=_help(
            "env worker processes, each stepping n_envs / workers envs (1: all in this process, "
            "DummyVecEnv; the result is the same either way)"
        ),
    )
    n_steps: int = field(default=100, metadata=_help("steps per env per rollout"))
    batch_size: int = field(default=32, metadata=_help("PPO minibatch size"))
    n_epochs: int = field(default=10, metadata=_help("PPO epochs per rollout"))
    lr: float = field(default=1e-4, metadata=_help("PPO Adam learning rate"))
    clip_range: float = field(default=0.1, metadata=_help("PPO clip ratio"))
    gae_lambda: float = field(default=0.98, metadata=_help("GAE lambda"))
    gamma: float = field(default=0.99, metadata=_help("discount (the original: 1; see the docstring)"))
    ent_coef: float = field(default=0.0, metadata=_help("entropy bonus coefficient"))
    net_arch: tuple[int, ...] = field(
        default=(128, 128), metadata=_help("hidden widths of the policy and value MLPs (tanh)")
    )
    policy_obs: Literal["features", "onehot", "raw"] = field(
        default="features",
        metadata=_help(
            "policy input: features (normalized factors, positions relative to the hand, held/touched "
            "flags, episode time; see explore/policy_obs.py), onehot (factors as they are, categorical "
            "one-hot) or raw (class indices)"
        ),
    )

    # --- intrinsic reward and the online dynamics model ---------------------------------------
    intrinsic_coef: float = field(
        default=0.1,
        metadata=_help(
            "intrinsic reward coefficient (the original's 1 left ELDEN below PPO alone on Thawing-v0 and "
            "the kitchen here: agent/explore/config.py)"
        ),
    )
    warmup_steps: int = field(
        default=2_000,
        metadata=_help(
            "env steps collected before the dynamics model trains; the intrinsic reward is 0 until then"
        ),
    )
    pretrain_updates: int = field(
        default=100,
        metadata=_help("dynamics updates on the warm-up data before the first intrinsic reward"),
    )
    updates_per_step: int = field(
        default=1, metadata=_help("dynamics updates per vectorized env step (Table 4: 1)")
    )
    update_every: int = field(
        default=1,
        metadata=_help(
            "vectorized env steps between dynamics updates (Table 4: 1; k: k times fewer updates of "
            "dyn_batch samples, k times fewer samples: at 4, ELDEN's step costs ~1.8x PPO alone's on "
            "Thawing instead of ~3x, but the model's detection ROC AUC there fell from 0.87-0.89 to 0.60-0.62)"
        ),
    )
    train_at: Literal["step", "rollout"] = field(
        default="step",
        metadata=_help("when the dynamics updates run: after every env step, or all at each rollout's end"),
    )
    overlap_updates: bool = field(
        default=True,
        metadata=_help(
            "run the dynamics updates in a background thread: with train_at=step each step's beside the "
            "next policy forward and env step (Kitchen-v0, 2 cores: ELDEN's step 1.68x -> 1.32x PPO "
            "alone's), with train_at=rollout each rollout's block beside PPO's update and the next "
            "rollout's collection; the same updates on the same data in the same order: results are "
            "identical (off: in line)"
        ),
    )
    reward_at: Literal["step", "rollout"] = field(
        default="rollout",
        metadata=_help(
            "when the intrinsic reward is computed: per env step with the model of that step, or for the "
            "whole rollout at its end in one batch (then added to SB3's rollout buffer and the returns "
            "and advantages recomputed)"
        ),
    )
    dyn_lr: float = field(default=3e-4, metadata=_help("dynamics Adam learning rate"))
    dyn_batch: int = field(default=32, metadata=_help("transitions per ensemble member per update"))
    ensemble: int = field(default=5, metadata=_help("ensemble members"))
    dyn_width: int = field(
        default=32, metadata=_help("width of the dynamics networks' MLPs and attention (4 heads)")
    )
    dyn_penalty_every: int = field(
        default=4,
        metadata=_help(
            "dynamics updates between those that carry the partial-derivative penalty, which then weighs "
            "this many times (the same expected gradient for a quarter of the double backwards at 4)"
        ),
    )
    dyn_lam: float = field(
        default=1e-3, metadata=_help("partial-derivative penalty after annealing (0: off)")
    )
    mixup_alpha: float = field(
        default=0.1, metadata=_help("mixup Beta(a, a) on all-categorical envs (0: off; never on continuous)")
    )
    intrinsic_centre: bool = field(
        default=True,
        metadata=_help(
            "subtract the intrinsic reward's running mean, so it is never a living bonus (success ends "
            "the episode)"
        ),
    )
    threshold: Literal["density", "fixed"] = field(
        default="density",
        metadata=_help(
            "edge threshold of the elden graph: density (follows the scores' scale so the graph keeps "
            "target_density of its off-diagonal entries) or fixed (epsilon)"
        ),
    )
    target_density: float = field(
        default=0.1,
        metadata=_help("share of off-diagonal graph entries that are edges, with threshold=density"),
    )
    reward_parents: Literal["all", "state"] = field(
        default="all",
        metadata=_help(
            "the graph columns ELDEN's reward reads: all (state factors and the action, as the original) "
            "or state (the action column left out of the threshold, the graph and the disagreement)"
        ),
    )
    epsilon: float = field(
        default=0.05,
        metadata=_help(
            "fixed threshold on |d prediction / d input| for an edge (elden, threshold=fixed); with "
            "threshold=density only the first reward batch's starting point"
        ),
    )
    categorical_output: Literal["prob", "log_prob", "sqrt_prob"] = field(
        default="prob",
        metadata=_help("what the graph differentiates for a categorical output: p, log p or 2 sqrt(p)"),
    )
    graph_score: str = field(
        default="probe:1:top2",
        metadata=_help(
            "elden's graph score (agent/graph.py): jacobian (exact, one backward per output slot), "
            "jacobian:top2 (only the 2 likeliest classes of each categorical output), probe:P[:top2] "
            "(P random projections, one backward each)"
        ),
    )
    cai_epsilon: float = field(default=0.1, metadata=_help("pCMI threshold for an edge (cai) [nats]"))
    per_alpha: float = field(default=0.5, metadata=_help("prioritized replay exponent (0: uniform)"))
    per_priority: Literal["step", "after"] = field(
        default="step",
        metadata=_help(
            "the losses the replay's priorities come from: step (each sample's own NLL in the update's "
            "forward, before the step: no second forward; with mixup, at its mixed input, which is then "
            "at least half its own) or after (a second forward of the unmixed batch after the step)"
        ),
    )
    replay_capacity: int = field(default=100_000, metadata=_help("dynamics replay size [transitions]"))

    def __post_init__(self) -> None:
        if isinstance(self.env_kwargs, str) or not all(isinstance(p, str) for p in self.env_kwargs):
            raise AgentConfigError(
                f"env_kwargs must be a sequence of KEY=VALUE strings, got {self.env_kwargs!r}"
            )
        object.__setattr__(self, "env_kwargs", tuple(self.env_kwargs))
        parse_env_kwargs(self.env_kwargs)
        try:
            score_variant(self.graph_score)
        except ValueError as e:
            raise AgentConfigError(f"graph_score: {e}") from None
        if self.method not in METHODS:
            raise AgentConfigError(f"unknown method {self.method!r}; valid methods: {', '.join(METHODS)}")
        if self.policy_obs not in ("features", "onehot", "raw"):
            raise AgentConfigError(
                f"policy_obs must be 'features', 'onehot' or 'raw', got {self.policy_obs!r}"
            )
        if self.threshold not in ("density", "fixed"):
            raise AgentConfigError(f"threshold must be 'density' or 'fixed', got {self.threshold!r}")
        if self.categorical_output not in ("prob", "log_prob", "sqrt_prob"):
            raise AgentConfigError(
                f"categorical_output must be 'prob', 'log_prob' or 'sqrt_prob', got {self.categorical_output!r}"
            )
        if not 0.0 < float(self.target_density) < 1.0:
            raise AgentConfigError(f"target_density must lie in (0, 1), got {self.target_density}")
        if not isinstance(self.ground_truth, bool):
            raise AgentConfigError(f"ground_truth must be True or False, got {self.ground_truth!r}")
        if self.reward_parents not in ("all", "state"):
            raise AgentConfigError(f"reward_parents must be 'all' or 'state', got {self.reward_parents!r}")
        if self.reward_at not in ("step", "rollout"):
            raise AgentConfigError(f"reward_at must be 'step' or 'rollout', got {self.reward_at!r}")
        if self.train_at not in ("step", "rollout"):
            raise AgentConfigError(f"train_at must be 'step' or 'rollout', got {self.train_at!r}")
        if self.per_priority not in ("step", "after"):
            raise AgentConfigError(f"per_priority must be 'step' or 'after', got {self.per_priority!r}")
        for name in ("steps", "checkpoint_every", "n_envs", "workers", "n_steps", "batch_size", "n_epochs",
                     "updates_per_step", "update_every", "dyn_batch", "dyn_penalty_every", "ensemble",
                     "dyn_width", "replay_capacity"):  # fmt: skip
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise AgentConfigError(f"{name} must be an integer >= 1, got {v!r}")
        for name in ("warmup_steps", "pretrain_updates"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                raise AgentConfigError(f"{name} must be an integer >= 0, got {v!r}")
        if self.ensemble < 2 and self.method in ("elden", "disagreement"):
            raise AgentConfigError(
                f"method {self.method!r} measures ensemble disagreement and needs ensemble >= 2, got "
                f"{self.ensemble}"
            )
        if self.dyn_width % 4:
            raise AgentConfigError(
                f"dyn_width must be a multiple of 4 (4 attention heads), got {self.dyn_width}"
            )
        if (
            self.batch_size < 2 or self.n_envs * self.n_steps < 2
        ):  # SB3 asserts both (advantage normalization)
            raise AgentConfigError(
                f"batch_size and the rollout size n_envs x n_steps must be >= 2, got {self.batch_size} and "
                f"{self.n_envs * self.n_steps}"
            )
        if self.batch_size > self.n_envs * self.n_steps:
            raise AgentConfigError(
                f"batch_size {self.batch_size} exceeds the rollout size n_envs x n_steps = "
                f"{self.n_envs * self.n_steps}; lower batch_size or raise n_steps"
            )
        for name in ("lr", "dyn_lr", "clip_range"):
            v = float(getattr(self, name))
            if not 0.0 < v < float("inf"):
                raise AgentConfigError(f"{name} must be finite and > 0, got {v}")
        for name in ("gae_lambda", "gamma", "per_alpha"):
            v = float(getattr(self, name))
            if not 0.0 <= v <= 1.0:
                raise AgentConfigError(f"{name} must lie in [0, 1], got {v}")
        for name in ("ent_coef", "intrinsic_coef", "dyn_lam", "mixup_alpha", "epsilon", "cai_epsilon"):
            v = float(getattr(self, name))
            if not 0.0 <= v < float("inf"):
                raise AgentConfigError(f"{name} must be finite and >= 0, got {v}")
        if not self.net_arch or any(int(w) < 1 for w in self.net_arch):
            raise AgentConfigError(f"net_arch must be one or more widths >= 1, got {self.net_arch}")
        object.__setattr__(self, "net_arch", tuple(int(w) for w in self.net_arch))

    # --- derived -----------------------------------------------------------------------------------
    @property
    def rollout_size(self) -> int:
        """Env steps per PPO rollout, over all envs."""
        return self.n_envs * self.n_steps

    @property
    def checkpoint_interval(self) -> int:
        """Env steps between checkpoints: `checkpoint_every` rounded up to whole rollouts."""
        r = self.rollout_size
        return -(-self.checkpoint_every // r) * r

    @property
    def total_steps(self) -> int:
        """The budget rounded up to whole rollouts (PPO collects whole rollouts)."""
        r = self.rollout_size
        return -(-self.steps // r) * r

    @property
    def uses_model(self) -> bool:
        return self.method != "none"

    def run_dir(self) -> Path:
        if self.out:
            return Path(self.out)
        return Path("runs") / run_name(self.env, self.env_kwargs) / self.method / f"seed{self.seed}"

    @property
    def env_kwargs_map(self) -> dict[str, Any]:
        """`env_kwargs` as the keyword arguments `gymnasium.make(env, **...)` gets."""
        return parse_env_kwargs(self.env_kwargs)

    @property
    def env_label(self) -> str:
        """The env id with its keyword arguments, for titles and printouts."""
        return self.env + (f" ({', '.join(self.env_kwargs)})" if self.env_kwargs else "")

    def replace(self, **changes: Any) -> TrainConfig:
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2, sort_keys=True)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> TrainConfig:
        """From `to_dict()`; a field added since `d` was saved takes the value that reproduces the run
        it describes (`ADDED_FIELDS`), so resuming an older run with today's defaults names the
        difference instead of silently changing it."""
        return config_from_dict(cls, {**ADDED_FIELDS, **d}, ("net_arch", "env_kwargs"))

    def differences(self, other: TrainConfig, ignore: frozenset[str] = RESUMABLE_CHANGES) -> dict[str, Any]:
        """{field: (self's value, other's value)} for the fields that differ, except `ignore`d ones."""
        a, b = self.to_dict(), other.to_dict()
        return {k: (a[k], b[k]) for k in a if k not in ignore and a[k] != b[k]}
