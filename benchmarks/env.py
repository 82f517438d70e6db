"""Kitchen env throughput, in one run: skill steps/s, the env's cost over its physics, workers, reset.

- Kitchen-v0 through `gymnasium.make`, one process, for two skill mixes: the scripted policy with
  20 % random skills (a data collector), and uniformly random skills (what an exploring agent
  starts with). Skill steps/s counts `env.step` time only (not the policy's, nor resets).
- env / physics-only, on the same steps: each run is repeated (the env is deterministic: the same
  episode again) with a probe that records every control step's start state and commands; those
  steps are then replayed with bare `mj_step` calls on a scratch `MjData` (the commands
  precomputed: one `ctrl` write and one `mj_step` per physics step). The ratio is the env's time
  over the replay's: what everything that is not `mj_step` costs (IK, facts, cooking, the
  dependency tracker, observations, Python), on exactly the states the env visited.
- Workers: n envs with random skills stepped in this process (DummyVecEnv) against the same envs
  and actions in `WorkerVecEnv` worker processes, `--workers` of them holding n / workers envs each,
  and one process per env (and SB3's SubprocVecEnv); wall-clock steps/s. These are the only
  wall-clock figures: they need the cores to be free. Beside them, the bound lock-step stepping puts
  on each layout, from the CPU time of every env step of the in-process run (`lockstep_model`): a
  vector step lasts as long as its slowest worker, so the spread of skill durations, not the
  workers' overhead, caps the speed-up; one process per env lets the kernel even it out. The
  comparison runs for each of `--envs` (8, 16, 32 envs: the same skill steps each): a worker's
  share is the sum of more skills, whose spread shrinks, so the bound rises with the vector's size.
  The layouts run in `--turns` rounds and each speed-up is the median of the rounds' ratios: on a
  shared host one round's one-process rate can be far off the next one's.
- The ceiling those are measured against: `--workers` free-running processes, each stepping its own
  env with random skills (no vector, no lock-step, no pipe), against one alone: on a shared or
  virtual machine the cores themselves may give less than `--workers` times one.
- Inside the mix's physics (`--no-breakdown` skips it): simulated time per skill, then one more
  replay of the same steps with MuJoCo's stage timers (collision, constraint solver, kinematics, ...),
  the solver's iterations per step, and the contacts per step by geom pair: where a physics step's
  time goes, and whether solver settings are a lever (they are not when the solver converges in
  one or two iterations).
- labels="none" (the kitchen envs `elden-kitchen train` makes): random skills in turns with the
  default rule labels, the time ratio (the dependency tracker's share).
- reset: `env.reset()` time, median and max over episodes.
- KitchenLowLevel-v0: control steps/s with random actions and its env / physics-only ratio.

Times are this thread's CPU time (`time.thread_time`) except for the workers: on a shared machine
other processes then do not inflate them. Run:
`python benchmarks/env.py [--skills 300] [--low-steps 1000] [--envs 8 16 32] [--vec-steps 40] [--workers 2] [--turns 3]
[--no-breakdown]`.
"""

from __future__ import annotations

import argparse
import copy
import os
import time
from collections.abc import Callable

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym
import mujoco
import numpy as np

import elden_kitchen  # noqa: F401
from elden_kitchen.kitchen_skills import SKILL_NAMES

KITCHEN = "elden_kitchen:elden_kitchen/Kitchen-v0"
LOW = "elden_kitchen:elden_kitchen/KitchenLowLevel-v0"
_STATE = mujoco.mjtState.mjSTATE_INTEGRATION
clock = time.thread_time


# The model fields the kitchen writes while it runs: a layout's fixture positions (each reset) and the
# melted butter's geom and weld (`physics.melt_into_puddle`). A replay restores each record's own, or
# an episode's steps would run against the fixtures of the last one.
MODEL_FIELDS = (
    "body_pos", "body_quat", "geom_type", "geom_size", "geom_rbound", "geom_pos", "geom_quat",
    "geom_sameframe", "geom_contype", "geom_conaffinity", "eq_data",
)  # fmt: skip


def ramp(start: np.ndarray, target: np.ndarray, n: int) -> list[np.ndarray]:
    """`data.ctrl` before each of the `n` physics steps of `KitchenSim.step(n, ctrl=target)` from the
    commands `start`: a linear ramp, exactly `target` at the last step."""
    return [(target - start) * (i / n) + start for i in range(1, n)] + [target]


class Probe:
    """Records each control step (state at its start, commands, physics steps, and the model fields
    the kitchen changes, `MODEL_FIELDS`) of an env's controller."""

    def __init__(self, env: gym.Env):
        base = env.unwrapped
        self.sim = base.sim
        self.ctl = base.skills.controller
        self.bare = self.ctl.step_fn
        self.records: list[tuple[np.ndarray, np.ndarray, np.ndarray | None, int]] = []
        self.fields: list[tuple[np.ndarray, ...]] = []  # per record; one tuple while nothing changes
        self.per_skill: dict[str, list[int]] = {}
        m, d = self.sim.model, self.sim.data
        size = mujoco.mj_stateSize(m, _STATE)

        def probed(n: int, ctrl: np.ndarray | None = None) -> None:
            state = np.empty(size)
            mujoco.mj_getState(m, d, state, _STATE)
            self.records.append((state, d.ctrl.copy(), None if ctrl is None else np.array(ctrl), n))
            last = self.fields[-1] if self.fields else None
            if last is None or not all(np.array_equal(getattr(m, f), v) for f, v in zip(MODEL_FIELDS, last)):
                last = tuple(getattr(m, f).copy() for f in MODEL_FIELDS)
            self.fields.append(last)
            self.bare(n, ctrl)

        self.ctl.step_fn = probed

    def _replayed(self, m: mujoco.MjModel, d: mujoco.MjData, restore: bool = True):
        """Each record (state, start, target, n), with `d` set to its start on `m` (its model fields
        restored first, unless not `restore`)."""
        applied = None
        for record, fields in zip(self.records, self.fields):
            if restore and fields is not applied:
                for name, value in zip(MODEL_FIELDS, fields):
                    getattr(m, name)[...] = value
                applied = fields
            mujoco.mj_setState(m, d, record[0], _STATE)
            mujoco.mj_forward(m, d)
            yield record

    def _model(self, model: mujoco.MjModel | None) -> mujoco.MjModel:
        # A copy: the replay writes the recorded model fields, and the env's own model stays as it is.
        return copy.deepcopy(self.sim.model) if model is None else model

    def replay(
        self, model: mujoco.MjModel | None = None, timer: Callable[[], float] = clock, restore: bool = True
    ) -> tuple[float, int]:
        """(physics-only seconds by `timer`, physics steps) of the recorded control steps, on a copy of
        the env's model or on `model` (a copy with other options: `benchmarks/physics_floor.py`).
        Without `restore`, every step runs on the model as the env left it (before session 17 this
        replay did so: the earlier episodes' steps ran against the last one's layout)."""
        m = self._model(model)
        clock = timer
        scratch = mujoco.MjData(m)
        total, steps = 0.0, 0
        for _, start, target, n in self._replayed(m, scratch, restore):
            if target is None:
                t = clock()
                mujoco.mj_step(m, scratch, nstep=n)
                total += clock() - t
            else:  # KitchenSim.step's ramp, precomputed
                rows = ramp(start, target, n)
                t = clock()
                for row in rows:
                    scratch.ctrl[:] = row
                    mujoco.mj_step(m, scratch)
                total += clock() - t
            steps += n
        return total, steps

    def check(self, model: mujoco.MjModel | None = None, restore: bool = True) -> tuple[int, int, float]:
        """Whether the replay runs the steps the env ran: (control steps compared, of them not ending
        exactly at the next record's start, the largest difference of a state entry). The commands
        are left out of the comparison (the controller may rewrite them between two control steps);
        a record followed by a reset (the next one's time is not later) is not compared; one in which
        the butter melted ends elsewhere (the model changed in the middle of it)."""
        m = self._model(model)
        scratch = mujoco.MjData(m)
        end = np.empty(mujoco.mj_stateSize(m, _STATE))
        keep = np.ones(len(end), bool)  # the state vector's entries but the commands
        at = 0
        for bit in range(int(mujoco.mjtState.mjNSTATE)):
            width = mujoco.mj_stateSize(m, mujoco.mjtState(1 << bit))
            if int(_STATE) & (1 << bit):
                if 1 << bit == int(mujoco.mjtState.mjSTATE_CTRL):
                    keep[at : at + width] = False
                at += width
        compared = off = 0
        worst = 0.0
        records = self._replayed(m, scratch, restore)
        for k, (state, start, target, n) in enumerate(records):
            for row in [None] * n if target is None else ramp(start, target, n):
                if row is not None:
                    scratch.ctrl[:] = row
                mujoco.mj_step(m, scratch)
            if k + 1 == len(self.records) or self.records[k + 1][0][0] <= state[0]:
                continue
            mujoco.mj_getState(m, scratch, end, _STATE)
            diff = float(np.abs(end - self.records[k + 1][0])[keep].max())
            compared += 1
            off += diff > 0
            worst = max(worst, diff)
        return compared, off, worst

    def inside_step(self) -> dict:
        """What a physics step of the recorded control steps is made of, from one more replay one
        `mj_step` at a time: MuJoCo's own stage timers (summed), the solver's iterations, the contact
        and constraint counts, and the geom pairs in contact (object names, wall segments pooled)."""
        m = self._model(None)
        d = mujoco.MjData(m)
        niter, ncon, nefc = [], [], []
        pairs: dict[tuple[str, str], int] = {}

        def name(g: int) -> str:
            full = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) or f"geom{g}"
            return full.rstrip("0123456789") if "wall" in full else full

        for _, start, target, n in self._replayed(m, d):
            for row in [None] * n if target is None else ramp(start, target, n):
                if row is not None:
                    d.ctrl[:] = row
                mujoco.mj_step(m, d)
                niter.append(int(d.solver_niter[0]))
                ncon.append(d.ncon)
                nefc.append(d.nefc)
                for c in d.contact[: d.ncon]:
                    a, b = sorted((name(c.geom1), name(c.geom2)))
                    pairs[a, b] = pairs.get((a, b), 0) + 1
        timers = {t.name.removeprefix("mjTIMER_"): d.timer[t].duration for t in _STAGES}
        return {"steps": len(niter), "timers": timers, "niter": np.array(niter), "ncon": np.array(ncon),
                "nefc": np.array(nefc), "pairs": pairs, "iterations": m.opt.iterations}  # fmt: skip


_T = mujoco.mjtTimer
_STAGES = (
    _T.mjTIMER_STEP, _T.mjTIMER_POS_KINEMATICS, _T.mjTIMER_POS_INERTIA, _T.mjTIMER_COL_BROAD,
    _T.mjTIMER_COL_NARROW, _T.mjTIMER_POS_MAKE, _T.mjTIMER_POS_PROJECT, _T.mjTIMER_VELOCITY,
    _T.mjTIMER_ACTUATION, _T.mjTIMER_CONSTRAINT, _T.mjTIMER_ADVANCE,
)  # fmt: skip


def print_inside_step(info: dict, skill_steps: dict[str, list[int]]) -> None:
    """The physics breakdown of a mix: simulated time per skill, then inside one physics step."""
    total = sum(sum(v) for v in skill_steps.values())
    print("  simulated time per skill (skill: count, mean simulated s, share of the physics steps):")
    for skill, v in sorted(skill_steps.items(), key=lambda kv: -sum(kv[1])):
        print(f"    {skill:<20} {len(v):4d} {np.mean(v) * 0.004:5.2f} s {sum(v) / total:5.1%}")
    t = info["timers"]
    step = t["STEP"]
    collision = t["COL_BROAD"] + t["COL_NARROW"]
    rest = step - collision - t["POS_KINEMATICS"] - t["POS_INERTIA"] - t["POS_MAKE"] - t["POS_PROJECT"]
    rest -= t["VELOCITY"] + t["ACTUATION"] + t["CONSTRAINT"] + t["ADVANCE"]
    share = {
        "collision (broad + narrow phase)": collision,
        "constraint solver": t["CONSTRAINT"],
        "kinematics + inertia": t["POS_KINEMATICS"] + t["POS_INERTIA"],
        "making the constraints": t["POS_MAKE"] + t["POS_PROJECT"],
        "velocity + actuation": t["VELOCITY"] + t["ACTUATION"],
        "integration (advance)": t["ADVANCE"],
        "the rest (passive forces, mass matrix)": rest,
    }
    print(
        f"  inside mj_step, MuJoCo's timers over {info['steps']} replayed steps "
        f"({step / info['steps'] * 1e6:.1f} us per step with the timers on):"
    )
    for k, v in share.items():
        print(f"    {k:<42} {v / step:5.1%}")
    n = info["niter"]
    print(
        f"  solver iterations per step: mean {n.mean():.2f}, 90th percentile {np.percentile(n, 90):.0f}, max "
        f"{n.max()} (of {info['iterations']}); contacts per step mean {info['ncon'].mean():.1f}, max {info['ncon'].max()}; "
        f"constraint rows mean {info['nefc'].mean():.1f}"
    )
    top = sorted(info["pairs"].items(), key=lambda kv: -kv[1])[:6]
    print(
        "  contacts per step by geom pair: "
        + ", ".join(f"{a}-{b} {c / info['steps']:.2f}" for (a, b), c in top)
    )


def step_skills(
    env: gym.Env, mode: str, n: int, seed: int, after: Callable[[int, int], None] | None = None
) -> tuple[float, float, int]:
    """(env.step CPU seconds, its wall seconds, physics steps) of `n` skills on Kitchen-v0 `env`:
    "mix" (the scripted policy, 20 % of its choices replaced by uniformly random skills) or "random".
    The first episode is reset with `seed`, the next ones as episodes end; `after(action, physics
    steps)` runs after each skill."""
    base = env.unwrapped
    ctl = base.skills.controller
    policy = base.make_scripted_policy()
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    policy.reset()
    busy = busy_wall = 0.0
    steps = 0
    for _ in range(n):
        if mode == "mix":
            a = policy(obs) if rng.random() > 0.2 else int(rng.integers(base.n_actions))
        else:
            a = int(rng.integers(base.n_actions))
        t, w = clock(), time.perf_counter()
        obs, _, term, trunc, _ = env.step(a)
        busy += clock() - t
        busy_wall += time.perf_counter() - w
        steps += ctl.physics_steps  # the controller counts each skill's physics steps from zero
        if after is not None:
            after(a, ctl.physics_steps)
        if term or trunc:
            obs, _ = env.reset()
            policy.reset()
    return busy, busy_wall, steps


def skills(
    mode: str, n: int, seed: int, probe: bool = False, labels: str = "rules"
) -> tuple[float, int, Probe | None]:
    """(env.step seconds, skills, probe) of `n` Kitchen-v0 skills (`step_skills`'s `mode`) on an env
    made with `labels`. With `probe`, `probe.per_skill` maps each skill's name to the physics steps
    of each of its calls."""
    env = gym.make(KITCHEN, labels=labels)
    p = Probe(env) if probe else None

    def tally(action: int, physics_steps: int) -> None:
        assert p is not None
        p.per_skill.setdefault(SKILL_NAMES[action], []).append(physics_steps)

    busy, _, _ = step_skills(env, mode, n, seed, tally if p else None)
    env.close()
    return busy, n, p


def resets(n: int, seed: int) -> np.ndarray:
    env = gym.make(KITCHEN)
    env.reset(seed=seed)
    times = []
    for _ in range(n):
        env.step(int(env.action_space.sample()))  # a changed state to reset from
        t = clock()
        env.reset()
        times.append(clock() - t)
    env.close()
    return np.array(times)


def low_level(n: int, seed: int, probe: bool = False) -> tuple[float, Probe | None]:
    env = gym.make(LOW)
    env.action_space.seed(seed)
    env.reset(seed=seed)
    p = Probe(env) if probe else None
    busy = 0.0
    for _ in range(n):
        a = env.action_space.sample()
        t = clock()
        _, _, term, trunc, _ = env.step(a)
        busy += clock() - t
        if term or trunc:
            env.reset()
    env.close()
    return busy, p


def _make_kitchen() -> gym.Env:
    return gym.make(KITCHEN)


class _Timed(gym.Wrapper):
    """Records the thread CPU time of each `step` [s]."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        self.times: list[float] = []

    def step(self, action):
        t = clock()
        out = self.env.step(action)
        self.times.append(clock() - t)
        return out


def vec_rate(kind: str, n_envs: int, steps: int, workers: int) -> tuple[float, np.ndarray | None]:
    """Wall-clock skill steps/s of n_envs Kitchen-v0 envs with random skills, and for "dummy" the
    (steps, n_envs) CPU seconds of each env step."""
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    fns = [_make_kitchen] * n_envs
    if kind == "dummy":
        venv = DummyVecEnv([lambda: _Timed(_make_kitchen())] * n_envs)
    elif kind == "subproc":
        venv = SubprocVecEnv(fns)
    else:
        from elden_kitchen.agent.explore.vec_env import WorkerVecEnv

        venv = WorkerVecEnv(fns, workers=workers, preload=("elden_kitchen",))
    venv.seed(0)
    venv.reset()
    rng = np.random.default_rng(0)
    venv.step(rng.integers(9, size=n_envs))  # warm
    times = None
    if kind == "dummy":
        for env in venv.envs:
            env.times.clear()
    t = time.perf_counter()
    for _ in range(steps):
        venv.step(rng.integers(9, size=n_envs))
    elapsed = time.perf_counter() - t
    if kind == "dummy":
        times = np.array([env.times for env in venv.envs]).T
    venv.close()
    return n_envs * steps / elapsed, times


def _shared_makespan(d: np.ndarray, cores: int) -> float:
    """Time to finish jobs `d` [s] sharing `cores` cores equally (the kernel's fair share), each job on
    at most one core at a time."""
    left, t, done = np.sort(d), 0.0, 0.0
    for k, size in enumerate(left):
        t += (size - done) / min(1.0, cores / (len(left) - k))
        done = size
    return t


def lockstep_model(times: np.ndarray, workers: int, cores: int) -> tuple[float, float]:
    """Speed-ups over one process that lock-step stepping of these env-step times (steps, n_envs) [s]
    allows on `cores` idle cores: (`workers` processes holding n_envs / workers envs each, as
    WorkerVecEnv groups them; one process per env, the kernel sharing the cores). Pipes and pickling
    not counted."""
    n = times.shape[1]
    groups = [list(range(w * n // workers, (w + 1) * n // workers)) for w in range(workers)]
    fixed = sum(max(row[g].sum() for g in groups) for row in times)
    shared = sum(_shared_makespan(row, cores) for row in times)
    total = float(times.sum())
    return total / fixed, total / shared


def _free_running(barrier, results, n: int, seed: int) -> None:  # a child process of `free_running`
    env = _make_kitchen()
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    env.step(int(rng.integers(9)))  # warm
    barrier.wait()
    t = time.perf_counter()
    for _ in range(n):
        _, _, term, trunc, _ = env.step(int(rng.integers(9)))
        if term or trunc:
            env.reset()
    results.put(time.perf_counter() - t)


def free_running(procs: int, n: int) -> float:
    """Wall-clock seconds until `procs` processes, each stepping its own Kitchen-v0 env through the same
    `n` random skills, are all done: no vector, no lock-step, no pipe: what the machine's cores give."""
    import multiprocessing as mp

    ctx = mp.get_context("spawn")
    barrier, results = ctx.Barrier(procs), ctx.Queue()
    # The same seed in every process: the same work (the env is deterministic), so only the cores differ.
    children = [ctx.Process(target=_free_running, args=(barrier, results, n, 0)) for _ in range(procs)]
    for c in children:
        c.start()
    times = [results.get() for _ in children]
    for c in children:
        c.join()
    return max(times)


def vector_comparison(n_envs: int, steps: int, workers: int, subproc: bool, turns: int = 3) -> None:
    """Prints the wall-clock comparison of `n_envs` envs in one process, in `workers` WorkerVecEnv
    workers and in one worker per env, with the lock-step bound of each layout (and SB3's
    SubprocVecEnv with `workers` envs when `subproc`). The layouts run in `turns` rounds, one after
    the other within each; each speed-up is the median over the rounds of the layout's rate over
    that round's one-process rate (a shared host's speed drifts between rounds, less within one)."""
    ones, manys, eachs, times = [], [], [], None
    for _ in range(turns):
        one, t = vec_rate("dummy", n_envs, steps, 1)
        times = t if times is None else np.concatenate([times, t])
        ones.append(one)
        try:
            manys.append(vec_rate("workers", n_envs, steps, workers)[0])
            eachs.append(vec_rate("workers", n_envs, steps, n_envs)[0])
        except ImportError:  # a build without WorkerVecEnv
            pass
    assert times is not None
    one = float(np.median(ones))
    line = (
        f"Kitchen-v0, {n_envs} envs, random skills, wall clock, median of {turns} rounds: 1 process "
        f"{one:7.1f} skill steps/s"
    )
    if manys:
        many = float(np.median(np.array(manys) / np.array(ones)))
        each = float(np.median(np.array(eachs) / np.array(ones)))
        print(
            f"{line}; WorkerVecEnv {workers} workers x {n_envs // workers} envs {many:.2f}x, "
            f"{n_envs} workers x 1 env {each:.2f}x (per round: "
            + ", ".join(f"{m / o:.2f}/{e / o:.2f}" for o, m, e in zip(ones, manys, eachs))
            + ")"
        )
    else:
        print(line)
    fixed, shared = lockstep_model(times, workers, workers)
    print(
        f"  lock-step bound on {workers} idle cores from these envs' step times (cv "
        f"{times.std() / times.mean():.2f}): {workers} workers x {n_envs // workers} envs "
        f"{fixed:.2f}x; one process per env {shared:.2f}x"
    )
    if subproc:
        sub, _ = vec_rate("subproc", workers, steps * n_envs // workers, 1)
        print(f"  SB3 SubprocVecEnv, {workers} envs in {workers} processes: {sub:7.1f} ({sub / one:.2f}x)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--skills", type=int, default=300, help="skill steps timed per mix")
    ap.add_argument("--low-steps", type=int, default=1000, help="low-level control steps to time")
    ap.add_argument("--resets", type=int, default=30)
    ap.add_argument(
        "--envs",
        type=int,
        nargs="+",
        default=[8, 16, 32],
        help="envs in the worker comparison, one comparison per value (lock-step evens out with more)",
    )
    ap.add_argument("--vec-steps", type=int, default=40, help="vector steps in the worker comparison")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--turns", type=int, default=3, help="rounds of the worker comparison (median)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--no-subproc", action="store_true", help="skip SB3's SubprocVecEnv (one process per env)"
    )
    ap.add_argument(
        "--no-breakdown", action="store_true", help="skip the mix's per-skill and inside-mj_step breakdown"
    )
    args = ap.parse_args()
    print(f"times: thread CPU time (workers: wall clock); load average {os.getloadavg()[0]:.1f} at the start")

    for mode, label in (("mix", "scripted + 20% random"), ("random", "random skills")):
        busy, n, _ = skills(mode, args.skills, args.seed)
        _, _, probe = skills(mode, args.skills, args.seed, probe=True)
        assert probe is not None
        physics, steps = probe.replay()
        print(
            f"Kitchen-v0, 1 process, {label}: {n / busy:7.1f} skill steps/s ({busy / n * 1e3:.2f} ms per skill, "
            f"{steps / n:.0f} physics steps = {steps / n * 0.004:.2f} s simulated each)"
        )
        print(
            f"  physics-only time of the same {steps} steps (bare mj_step on the visited states): "
            f"{physics:.2f} s ({physics / steps * 1e6:.1f} us per step) -> env / physics = {busy / physics:.2f}x"
        )
        if mode == "mix" and not args.no_breakdown:
            print_inside_step(probe.inside_step(), probe.per_skill)

    # labels="none" (training's kitchen envs): the same random skills, in turns with the rule labels
    turns = {"rules": 0.0, "none": 0.0}
    chunk = max(args.skills // 4, 1)
    for k in range(4):
        for labels in turns:
            turns[labels] += skills("random", chunk, args.seed + k, labels=labels)[0]
    print(
        f"  labels='none' (no dependency tracker), random skills, 4 x {chunk} in turns with the rule labels: "
        f"{4 * chunk / turns['none']:7.1f} vs {4 * chunk / turns['rules']:7.1f} skill steps/s "
        f"({turns['none'] / turns['rules']:.3f}x the time)"
    )

    r = resets(args.resets, args.seed)
    print(
        f"Kitchen-v0 reset: {np.median(r) * 1e3:.2f} ms median, {r.max() * 1e3:.2f} ms max ({len(r)} resets)"
    )

    # The ceiling: as many free-running processes as workers, each with its own env, the same skills.
    n_free = max(1, args.vec_steps * args.envs[0] // args.workers)
    alone = free_running(1, n_free)
    together = free_running(args.workers, n_free)
    print(
        f"Kitchen-v0, free-running processes (each its own env, {n_free} random skills, wall clock): "
        f"{args.workers} at once {args.workers * alone / together:.2f}x one alone: what {args.workers} "
        "cores give without lock-step or pipes"
    )
    for k, n_envs in enumerate(args.envs):
        # The same skill steps for every size: fewer vector steps for the larger vectors.
        steps = max(1, args.vec_steps * args.envs[0] // n_envs)
        vector_comparison(n_envs, steps, args.workers, k == 0 and not args.no_subproc, args.turns)

    busy, _ = low_level(args.low_steps, args.seed)
    _, probe = low_level(args.low_steps, args.seed, probe=True)
    assert probe is not None
    physics, steps = probe.replay()
    print(
        f"KitchenLowLevel-v0: {args.low_steps / busy:7.1f} control steps/s; physics-only of the same {steps} "
        f"steps {physics:.2f} s -> env / physics = {busy / physics:.2f}x"
    )


if __name__ == "__main__":
    main()
