"""The loop of one env worker process of `vec_env.WorkerVecEnv`: a group of envs stepped one after the other.

Light on purpose (no stable-baselines3, no torch at import): a worker only runs envs. It follows SB3's
VecEnv conventions for each env of its group: on done, `info["terminal_observation"]` holds the last
observation, `info["TimeLimit.truncated"]` says a time-out, and the env is reset at once. Before the
envs are built the numeric libraries get one thread each: the workers are the parallelism, and a
BLAS or OpenMP pool per worker only oversubscribes the cores.
"""

from __future__ import annotations

import os
import pickle
import sys
import traceback
from typing import Any

import cloudpickle
import numpy as np

THREAD_VARS = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "NUMEXPR_NUM_THREADS")
"""Environment variables that cap the numeric libraries' thread pools (set to 1 in every worker)."""


def one_thread() -> None:
    """Cap this process's numeric thread pools at one thread (those already loaded, and later ones)."""
    for var in THREAD_VARS:
        os.environ[var] = "1"
    torch = sys.modules.get("torch")
    if torch is not None:
        torch.set_num_threads(1)


def _stack(obs: list[Any]) -> Any:
    if isinstance(obs[0], dict):
        return {k: np.stack([o[k] for o in obs]) for k in obs[0]}
    return np.stack(obs)


class WorkerError:
    """An exception raised in a worker, sent back in place of the answer (the parent re-raises it)."""

    def __init__(self, error: BaseException):
        self.text = "".join(traceback.format_exception(error)).rstrip()


def work(remote: Any, parent_remote: Any, payload: bytes) -> None:
    """Serve commands on `remote` for the envs that `payload` (cloudpickled factories) builds."""
    parent_remote.close()
    one_thread()
    failed: WorkerError | None = None
    try:
        envs = [fn() for fn in cloudpickle.loads(payload)]
    except Exception as e:  # reported at the parent's first command
        envs, failed = [], WorkerError(e)
    one_thread()  # a factory may have imported torch
    while True:
        try:
            cmd, data = remote.recv()
        except (EOFError, KeyboardInterrupt):
            break
        if failed is not None:
            remote.send(failed)
            if cmd == "close":
                break
            continue
        try:
            if not _serve(remote, envs, cmd, data):
                break
        except Exception as e:
            remote.send(WorkerError(e))


def _serve(remote: Any, envs: list[Any], cmd: str, data: Any) -> bool:
    """Answer one command; False after "close"."""
    if cmd == "step":
        obs, rews, dones, infos, resets = [], [], [], [], []
        for env, action in zip(envs, data, strict=True):
            o, r, term, trunc, info = env.step(action)
            done = bool(term or trunc)
            info["TimeLimit.truncated"] = bool(trunc and not term)
            reset_info: dict = {}
            if done:
                info["terminal_observation"] = o
                o, reset_info = env.reset()
            obs.append(o)
            rews.append(r)
            dones.append(done)
            infos.append(info)
            resets.append(reset_info)
        remote.send((_stack(obs), np.array(rews, dtype=np.float32), np.array(dones), infos, resets))
    elif cmd == "reset":
        seeds, options = data
        out = [
            env.reset(seed=s, **({"options": o} if o else {}))
            for env, s, o in zip(envs, seeds, options, strict=True)
        ]
        remote.send((_stack([o for o, _ in out]), [i for _, i in out]))
    elif cmd == "get_attr":
        name, local = data
        remote.send([envs[i].get_wrapper_attr(name) for i in local])
    elif cmd == "set_attr":
        name, value, local = data
        for i in local:
            setattr(envs[i], name, value)
        remote.send(None)
    elif cmd == "env_method":
        name, args, kwargs, local = data
        remote.send([envs[i].get_wrapper_attr(name)(*args, **kwargs) for i in local])
    elif cmd == "is_wrapped":
        cls, local = data
        remote.send([_is_wrapped(envs[i], cls) for i in local])
    elif cmd == "render":
        remote.send([env.render() for env in envs])
    elif cmd == "snapshot":
        remote.send(pickle.dumps(envs, protocol=pickle.HIGHEST_PROTOCOL))
    elif cmd == "restore":
        new = pickle.loads(data)  # sent by the parent, from envs it has already checked
        if len(new) != len(envs):
            raise ValueError(f"restore needs {len(envs)} envs for this worker, got {len(new)}")
        for env in envs:
            env.close()
        envs[:] = new
        remote.send(None)
    elif cmd == "module":
        remote.send(type(envs[data].unwrapped).__module__)
    elif cmd == "spaces":
        remote.send((envs[0].observation_space, envs[0].action_space, len(envs)))
    elif cmd == "close":
        for env in envs:
            env.close()
        remote.send(None)
        remote.close()
        return False
    else:
        raise NotImplementedError(f"worker command {cmd!r}")
    return True


def _is_wrapped(env: Any, cls: type) -> bool:
    while env is not None:
        if isinstance(env, cls):
            return True
        env = getattr(env, "env", None)
    return False
