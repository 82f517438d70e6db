"""`elden-kitchen demo`: the scripted policy cooks a meatball in a few seeded kitchens.

Prints, per episode, every skill with its outcome, reason and simulated duration, then the stages
reached, the simulated time and the wall time.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

from ..errors import ConfigError
from .checks import check_seed


@dataclass(frozen=True)
class Config:
    episodes: int = field(default=3, metadata={"help": "number of episodes"})
    seed: int = field(default=0, metadata={"help": "layout seed of the first episode (then seed+1, ...)"})
    max_skills: int = field(default=100, metadata={"help": "skills per episode at most"})
    quiet: bool = field(default=False, metadata={"help": "print one line per episode only"})

    def __post_init__(self) -> None:
        if self.episodes < 1:
            raise ConfigError(f"--episodes must be >= 1, got {self.episodes}")
        check_seed(self.seed, span=self.episodes)
        if self.max_skills < 1:
            raise ConfigError(f"--max-skills must be >= 1, got {self.max_skills}; the task needs about 40")


def run(cfg: Config) -> int:
    from ..kitchen_skills import SKILL_NAMES, KitchenSkills
    from ..policy import ScriptedPolicy
    from ..sim import KitchenSim
    from ..task import stage_level

    sim = KitchenSim()
    skills = KitchenSkills(sim)
    policy = ScriptedPolicy(sim, skills)
    solved = 0
    for ep in range(cfg.episodes):
        seed = cfg.seed + ep
        sim.reset(seed)
        policy.reset()
        if not cfg.quiet:
            print(f"episode {ep} (layout seed {seed})")
        t0 = time.perf_counter()
        n = 0
        for n in range(1, cfg.max_skills + 1):
            action = policy()
            result = skills.run(action)
            if not cfg.quiet:
                mark = "ok  " if result.success else "FAIL"
                print(f"  {n:3d} {SKILL_NAMES[action]:18s} {mark} {result.sim_time:5.2f} s  {result.reason}")
            if sim.predicates.success or sim.predicates.failed:
                break
        wall = time.perf_counter() - t0
        pred = sim.predicates
        solved += pred.success
        outcome = (
            "success" if pred.success else ("lost (meatball overcooked)" if pred.failed else "not solved")
        )
        reached = [name for name, ok in pred.stages().items() if ok]
        print(
            f"episode {ep}: {outcome} after {n} skills, {sim.time:.1f} s simulated, {wall:.2f} s wall; "
            f"stage {stage_level(pred)}/7 ({', '.join(reached) or 'none'})"
        )
    print(f"solved {solved} of {cfg.episodes} episodes")
    return 0
