"""The VecEnv wrapper that adds the intrinsic reward, and the policy's view of a factored observation.

`IntrinsicRewardVecEnv` sits between SB3 and a `DummyVecEnv` of factored envs (a Dict observation
keyed by factor name). Per step it flattens s and s' in the spec's factor order (s' is the true last
observation `infos[i]["terminal_observation"]` when env i is done, since the returned observation is
then already the reset one), asks the `DynamicsLearner` for one intrinsic reward per env, scales it
by the coefficient and adds it to the env's reward. With `centre` (the default) the reward is first
centred by a running mean (`rewards.RunningCentre`), so it is never a living bonus that makes success
(which ends the episode) the worse choice; `step_stats` keep the uncentred mean as `r_int_raw`.
Each info gets `r_ext` and `r_int` (the scaled, centred part); at an episode's end it also gets `exploration_episode`: extrinsic and intrinsic return,
length, success (any step's `info["success"]`) and normalized stage (the largest
`info["normalized_stage"]` of the episode; NaN when the env reports none).

With `defer` (`TrainConfig.reward_at="rollout"`) the wrapper only records each step's transition
(the step's reward is the env's; `info["r_int"]` is 0), and `score_rollout()` (the callback calls it
at the rollout's end) scores all of them in one batch with the model as it is then, centres them as
one batch and returns the (steps, envs) intrinsic rewards for the rollout buffer; the episodes'
intrinsic returns are completed then. One batch of n_steps x n_envs transitions costs a fraction of
n_steps batches of n_envs (per-call overhead dominates a graph score at batch 8).

The policy sees the encoder's view: `policy_obs.PolicyFeatures` (the training default), or
`PolicyObservation`'s encoding: one float32 Box per factor, categorical variables
one-hot (so SB3's MultiInputPolicy reads classes, not class indices as magnitudes), continuous
variables as they are. The terminal observation in `infos` is encoded the same way, as SB3 bootstraps
time-outs from it.

`WorkerVecEnv` steps the envs in worker processes, each holding a group of them (n_envs / workers,
stepped one after the other in the worker): one process per core, with the long and short skills of
a group evening out, rather than one process per env waiting in lockstep for the slowest skill.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import pickle
from collections.abc import Callable, Mapping, Sequence
from typing import Any, cast

import cloudpickle
import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper
from stable_baselines3.common.vec_env.base_vec_env import VecEnvIndices

from ..errors import AgentConfigError
from ..spec import FactorSpecLike, SpecView
from . import env_worker
from .learner import DynamicsLearner
from .rewards import RunningCentre


class PolicyObservation:
    """Factor-keyed observations -> the policy's Dict of float32 Box (`onehot`) or unchanged (`raw`)."""

    def __init__(self, spec: SpecView, onehot: bool = True, raw_space: spaces.Dict | None = None):
        self.spec, self.onehot = spec, onehot
        self._plan: dict[str, tuple[np.ndarray, np.ndarray, list[tuple[int, int, int]], int]] = {}
        for f in spec.factors:
            cont_src: list[int] = []
            cont_dst: list[int] = []
            cats: list[tuple[int, int, int]] = []
            slot = col = 0
            for v in f.variables:
                if v.kind == "continuous":
                    cont_src += range(slot, slot + v.size)
                    cont_dst += range(col, col + v.size)
                    col += v.size
                else:
                    cats.append((slot, col, v.n_classes))
                    col += v.n_classes
                slot += v.size
            self._plan[f.name] = (np.asarray(cont_src, np.int64), np.asarray(cont_dst, np.int64), cats, col)
        if onehot:
            self.space = spaces.Dict(
                {
                    name: spaces.Box(-np.inf, np.inf, (plan[3],), np.float32)
                    for name, plan in self._plan.items()
                }
            )
        else:
            self.space = raw_space or spaces.Dict(
                {f.name: spaces.Box(-np.inf, np.inf, (f.size,), np.float32) for f in spec.factors}
            )

    def __call__(self, obs: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        """A batch {factor: (n, size)} -> {factor: (n, width)}."""
        if not self.onehot:
            return {name: np.asarray(obs[name], np.float32) for name in self.spec.names}
        out = {}
        for name, (cont_src, cont_dst, cats, width) in self._plan.items():
            a = np.asarray(obs[name], np.float32)
            a = a.reshape(len(a), -1)
            enc = np.zeros((len(a), width), np.float32)
            enc[:, cont_dst] = a[:, cont_src]
            for slot, col, n_classes in cats:
                cls = np.clip(np.rint(a[:, slot]).astype(np.int64), 0, n_classes - 1)
                enc[np.arange(len(a)), col + cls] = 1.0
            out[name] = enc
        return out

    def single(self, obs: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        """One observation {factor: (size,)} -> {factor: (width,)}."""
        batch = self({k: np.asarray(obs[k])[None] for k in self.spec.names})
        return {k: v[0] for k, v in batch.items()}

    def flat(self, obs: Mapping[str, np.ndarray]) -> np.ndarray:
        """A batch {factor: (n, size)} -> (n, D) float32 in the spec's factor order."""
        return np.concatenate(
            [np.asarray(obs[name], np.float32).reshape(len(obs[name]), -1) for name in self.spec.names],
            axis=1,
        )


class IntrinsicRewardVecEnv(VecEnvWrapper):
    """Adds `coef` x the learner's intrinsic reward to every step's reward (see the module docstring).

    venv: a VecEnv of factored envs; spec: their factor spec (default: read from env 0's
    `factor_spec`); learner: the run's DynamicsLearner, or None for PPO alone (intrinsic reward
    exactly 0); coef: intrinsic reward coefficient; onehot: the policy's observation encoding;
    centre: subtract the intrinsic reward's running mean (see the module docstring); encoder: the
    policy's observation encoder in place of `PolicyObservation` (e.g. `policy_obs.PolicyFeatures`).
    """

    def __init__(
        self,
        venv: VecEnv,
        spec: FactorSpecLike | Any | None = None,
        learner: DynamicsLearner | None = None,
        coef: float = 1.0,
        onehot: bool = True,
        centre: bool = True,
        encoder: Any = None,
        defer: bool = False,
    ):
        if spec is None:
            spec = venv.get_attr("factor_spec", indices=[0])[0]
        self.spec = SpecView.of(spec)
        raw_space = venv.observation_space if isinstance(venv.observation_space, spaces.Dict) else None
        self.encoder = encoder or PolicyObservation(self.spec, onehot, raw_space)
        super().__init__(venv, observation_space=self.encoder.space)
        self.learner, self.coef = learner, float(coef)
        self.defer = bool(defer) and learner is not None
        # Deferred steps of this rollout: (s, a, true s', model started) and the episodes they ended.
        self._deferred: list[tuple[np.ndarray, np.ndarray, np.ndarray, bool]] = []
        self._deferred_ends: list[list[tuple[int, dict[str, float]]]] = []
        self._int_at_defer = np.zeros(self.num_envs)
        self.centre = RunningCentre() if centre else None
        n = self.num_envs
        self._last_flat: np.ndarray | None = None
        self._actions: np.ndarray | None = None
        self.last_transition: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self.completed: list[dict[str, float]] = []
        self.step_stats: dict[str, float] = {}
        self._ep = {k: np.zeros(n) for k in ("ext", "int", "len", "success")}
        self._ep["stage"] = np.full(n, np.nan)

    def reset(self) -> dict[str, np.ndarray]:
        obs = cast(dict[str, np.ndarray], self.venv.reset())
        self._last_flat = self.encoder.flat(obs)
        for k, v in self._ep.items():
            v[:] = np.nan if k == "stage" else 0.0
        return self.encoder(obs)

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.array(actions)
        self.venv.step_async(actions)

    def step_wait(self) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray, list[dict]]:
        vec_obs, rew, dones, infos = self.venv.step_wait()
        obs = cast(dict[str, np.ndarray], vec_obs)
        if self._last_flat is None or self._actions is None:
            raise RuntimeError("step_wait before reset/step_async")
        next_flat = self.encoder.flat(obs)
        true_next = next_flat.copy()
        for d in np.flatnonzero(dones):
            term = infos[d].get("terminal_observation")
            if term is not None:
                true_next[d] = self.encoder.flat({k: np.asarray(term[k])[None] for k in self.spec.names})[0]
                infos[d]["terminal_observation"] = self.encoder.single(term)
        self.last_transition = (self._last_flat, self._actions, true_next)
        r_int = np.zeros(self.num_envs)
        if self.defer:
            if not self._deferred:
                self._int_at_defer = self._ep["int"].copy()
            started = self.learner is not None and self.learner.started
            self._deferred.append((self._last_flat, self._actions, true_next, started))
            self._deferred_ends.append([])
        elif self.learner is not None and self.learner.started:
            r_int = self._score(self._last_flat, self._actions, true_next, steps=1)
        rew = np.asarray(rew, np.float64)
        ep = self._ep
        ep["ext"] += rew
        ep["int"] += r_int
        ep["len"] += 1
        for i, info in enumerate(infos):
            info["r_ext"], info["r_int"] = float(rew[i]), float(r_int[i])
            if info.get("success", False):
                ep["success"][i] = 1.0
            stage = info.get("normalized_stage")
            if stage is not None:
                ep["stage"][i] = np.fmax(ep["stage"][i], float(stage))
            if dones[i]:
                summary = {
                    "ext_return": float(ep["ext"][i]), "int_return": float(ep["int"][i]),
                    "length": float(ep["len"][i]), "success": float(ep["success"][i]),
                    "normalized_stage": float(ep["stage"][i]),
                }  # fmt: skip
                info["exploration_episode"] = summary
                self.completed.append(summary)
                if self.defer:
                    self._deferred_ends[-1].append((i, summary))
                for key, acc in ep.items():
                    acc[i] = np.nan if key == "stage" else 0.0
        self._last_flat = next_flat
        return self.encoder(obs), (rew + r_int).astype(np.float32), dones, infos

    def _score(self, obs: np.ndarray, action: np.ndarray, next_obs: np.ndarray, steps: int) -> np.ndarray:
        """The scaled, centred intrinsic reward of a batch of `steps` vector steps' transitions; its
        statistics go into `step_stats` weighted by `steps`, so their means stay per vector step."""
        assert self.learner is not None
        raw, stats = self.learner.reward(obs, action, next_obs)
        stats = {**stats, "r_int_raw": float(np.mean(raw))}
        for k, v in stats.items():
            self.step_stats[k] = self.step_stats.get(k, 0.0) + v * steps
        self.step_stats["n"] = self.step_stats.get("n", 0.0) + steps
        return self.coef * (self.centre(raw) if self.centre is not None else raw)

    def score_rollout(self) -> np.ndarray | None:
        """With `defer`: the scaled, centred intrinsic rewards (steps, envs) of the steps since the
        last call, scored in one batch (0 for steps before the model started); the episodes that
        ended in them get their intrinsic return. None when nothing was deferred."""
        if not self.defer or not self._deferred:
            return None
        steps = self._deferred
        self._deferred = []
        ends, self._deferred_ends = self._deferred_ends, []
        n = self.num_envs
        r_int = np.zeros((len(steps), n))
        live = [t for t, step in enumerate(steps) if step[3]]
        if live and self.learner is not None:
            obs, act, nxt = (np.concatenate([steps[t][k] for t in live]) for k in range(3))
            r_int[live] = self._score(obs, act, nxt, steps=len(live)).reshape(len(live), n)
        acc = self._int_at_defer.copy()
        for t, ended in enumerate(ends):
            acc += r_int[t]
            for i, summary in ended:
                summary["int_return"] = float(acc[i])
                acc[i] = 0.0
        # The episodes still running carry their intrinsic return so far into the next rollout.
        self._ep["int"][:] = acc
        return r_int

    def pop_completed(self) -> list[dict[str, float]]:
        out, self.completed = self.completed, []
        return out

    def pop_step_stats(self) -> dict[str, float]:
        """Mean per step of the reward statistics since the last call (graph density, ...)."""
        n = self.step_stats.pop("n", 0.0)
        out = {k: v / n for k, v in self.step_stats.items()} if n else {}
        self.step_stats = {}
        return out

    def state_dict(self) -> dict[str, Any]:
        if self._deferred:
            raise RuntimeError(
                "a checkpoint between rollouts only: this rollout's deferred rewards are not scored yet"
            )
        return {
            "last_flat": None if self._last_flat is None else self._last_flat.copy(),
            "episode": {k: v.copy() for k, v in self._ep.items()},
            "completed": list(self.completed),
            "step_stats": dict(self.step_stats),
            "centre": None if self.centre is None else self.centre.state_dict(),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self._last_flat = state["last_flat"]
        self._ep = {k: np.asarray(v).copy() for k, v in state["episode"].items()}
        self.completed = list(state["completed"])
        self.step_stats = dict(state["step_stats"])
        if self.centre is not None and state.get("centre") is not None:
            self.centre.load_state_dict(state["centre"])


def _recv(remote: Any) -> Any:
    answer = remote.recv()
    if isinstance(answer, env_worker.WorkerError):
        raise RuntimeError(f"an env worker failed:\n{answer.text}")
    return answer


def default_workers() -> int:
    """One worker per core this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


class WorkerVecEnv(VecEnv):
    """An SB3 VecEnv whose envs live in `workers` processes, `len(env_fns) / workers` each (in order:
    env i in worker i * workers // n_envs), stepped one after the other inside a worker.

    Same semantics as `SubprocVecEnv` (auto-reset, `terminal_observation`, seeds and options used
    once at the next `reset`), so PPO and the wrappers above see no difference. Each worker caps its
    numeric libraries at one thread (`env_worker.one_thread`). `snapshot()` pickles every env
    mid-episode (the format of `pickle.dumps(DummyVecEnv.envs)`), and `restore(envs)` continues them. start_method: multiprocessing's ("forkserver" by default where available, else
    "spawn"; "fork" is not safe with torch's threads in the parent). preload: modules the forkserver
    imports once, before it forks the workers (e.g. the package that registers the envs): a worker
    then starts in about a second instead of importing them anew (~10 s with torch on a busy
    machine); it takes effect only if this process has not started its forkserver yet.
    """

    def __init__(
        self,
        env_fns: Sequence[Callable[[], Any]],
        workers: int | None = None,
        start_method: str | None = None,
        preload: Sequence[str] = (),
    ):
        n = len(env_fns)
        workers = default_workers() if workers is None else workers
        if isinstance(workers, bool) or not isinstance(workers, int) or not 1 <= workers:
            raise AgentConfigError(f"workers must be a whole number >= 1, got {workers!r}")
        if n < 1:
            raise AgentConfigError("WorkerVecEnv needs at least one env factory")
        workers = min(workers, n)
        if start_method is None:
            start_method = "forkserver" if "forkserver" in mp.get_all_start_methods() else "spawn"
        ctx = mp.get_context(start_method)
        if start_method == "forkserver":
            ctx.set_forkserver_preload([env_worker.__name__, *preload])
        self.groups = [list(range(w * n // workers, (w + 1) * n // workers)) for w in range(workers)]
        self._where = [(w, j) for w, group in enumerate(self.groups) for j in range(len(group))]
        self.remotes, self.processes = [], []
        saved = {v: os.environ.get(v) for v in env_worker.THREAD_VARS}
        os.environ.update({v: "1" for v in env_worker.THREAD_VARS})  # inherited by the workers
        try:
            for group in self.groups:
                remote, work_remote = ctx.Pipe()
                payload = cloudpickle.dumps([env_fns[i] for i in group])
                p = ctx.Process(  # type: ignore[attr-defined]
                    target=env_worker.work, args=(work_remote, remote, payload), daemon=True
                )
                p.start()
                work_remote.close()
                self.remotes.append(remote)
                self.processes.append(p)
        finally:
            for v, old in saved.items():
                if old is None:
                    os.environ.pop(v, None)
                else:
                    os.environ[v] = old
        self.waiting, self.closed = False, False
        self.remotes[0].send(("spaces", None))
        observation_space, action_space, _ = _recv(self.remotes[0])
        super().__init__(n, observation_space, action_space)

    @property
    def workers(self) -> int:
        return len(self.groups)

    def _gather(self, parts: list[Any]) -> Any:
        if isinstance(parts[0], dict):
            return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
        return np.concatenate(parts)

    def step_async(self, actions: np.ndarray) -> None:
        actions = np.asarray(actions)
        for remote, group in zip(self.remotes, self.groups, strict=True):
            remote.send(("step", actions[group]))
        self.waiting = True

    def step_wait(self) -> tuple[Any, np.ndarray, np.ndarray, list[dict]]:
        results = [_recv(remote) for remote in self.remotes]
        self.waiting = False
        obs = self._gather([r[0] for r in results])
        rews = np.concatenate([r[1] for r in results])
        dones = np.concatenate([r[2] for r in results])
        infos = [info for r in results for info in r[3]]
        self.reset_infos = [info for r in results for info in r[4]]
        return obs, rews, dones, infos

    def reset(self) -> Any:
        for remote, group in zip(self.remotes, self.groups, strict=True):
            remote.send(("reset", ([self._seeds[i] for i in group], [self._options[i] for i in group])))
        results = [_recv(remote) for remote in self.remotes]
        self.reset_infos = [info for r in results for info in r[1]]
        self._reset_seeds()
        self._reset_options()
        return self._gather([r[0] for r in results])

    def close(self) -> None:
        if self.closed:
            return
        if self.waiting:
            for remote in self.remotes:
                remote.recv()
        for remote in self.remotes:
            remote.send(("close", None))
        for remote, p in zip(self.remotes, self.processes, strict=True):
            remote.recv()
            p.join()
            remote.close()
        self.closed = True

    def _ask(self, cmd: str, args: tuple, indices: VecEnvIndices) -> list[Any]:
        """Send `cmd` with `args` + (local indices,) to the workers holding `indices`; results in order."""
        wanted = self._get_indices(indices)
        by_worker: dict[int, list[int]] = {}
        for i in wanted:
            by_worker.setdefault(self._where[i][0], []).append(self._where[i][1])
        for w, local in by_worker.items():
            self.remotes[w].send((cmd, (*args, local)))
        answers = {w: iter(_recv(self.remotes[w])) for w in by_worker}
        return [next(answers[self._where[i][0]]) for i in wanted]

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        return self._ask("get_attr", (attr_name,), indices)

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        wanted = self._get_indices(indices)
        by_worker: dict[int, list[int]] = {}
        for i in wanted:
            by_worker.setdefault(self._where[i][0], []).append(self._where[i][1])
        for w, local in by_worker.items():
            self.remotes[w].send(("set_attr", (attr_name, value, local)))
        for w in by_worker:
            _recv(self.remotes[w])

    def env_method(
        self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **method_kwargs: Any
    ) -> list[Any]:
        return self._ask("env_method", (method_name, method_args, method_kwargs), indices)

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        return self._ask("is_wrapped", (wrapper_class,), indices)

    def get_images(self) -> Sequence[np.ndarray | None]:
        for remote in self.remotes:
            remote.send(("render", None))
        return [frame for remote in self.remotes for frame in _recv(remote)]

    def snapshot(self) -> bytes:
        """Every env pickled mid-episode (RNGs, simulation, wrappers): `pickle` of the list of envs in
        env order, the format of a DummyVecEnv's `pickle.dumps(venv.envs)`."""
        for remote in self.remotes:
            remote.send(("snapshot", None))
        envs = [env for remote in self.remotes for env in pickle.loads(_recv(remote))]  # our own workers'
        return pickle.dumps(envs, protocol=pickle.HIGHEST_PROTOCOL)

    def restore(self, envs: Sequence[Any]) -> None:
        """Replace every env by the given ones (e.g. a checkpoint's, unpickled by the caller), in env
        order: their episodes continue where they were."""
        if len(envs) != self.num_envs:
            raise AgentConfigError(f"restore needs {self.num_envs} envs, got {len(envs)}")
        for remote, group in zip(self.remotes, self.groups, strict=True):
            remote.send(("restore", pickle.dumps([envs[i] for i in group], protocol=pickle.HIGHEST_PROTOCOL)))
        for remote in self.remotes:
            _recv(remote)

    def unwrapped_module(self, index: int) -> str:
        """The module of env `index`'s unwrapped class."""
        w, j = self._where[index]
        self.remotes[w].send(("module", j))
        return _recv(self.remotes[w])
