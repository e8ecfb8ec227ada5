"""A vectorised env with one worker process per core, each stepping its share of the envs in sequence.

SB3's ``SubprocVecEnv`` starts one process per env (24 with the paper's settings): on a 2-core machine that
is 24 interpreters contending for 2 cores, 24 pipe round trips and 24 unpickled observation dicts stacked
again in the learner every step. Here each worker runs a ``DummyVecEnv`` over its slice and sends back one
dict of already stacked arrays, which the learner joins with one concatenate per key.
"""

from __future__ import annotations

import multiprocessing as mp
import os
from collections.abc import Callable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv
from stable_baselines3.common.vec_env.base_vec_env import CloudpickleWrapper, VecEnvIndices, VecEnvStepReturn


def _worker(remote, parent_remote, fns_wrapper: CloudpickleWrapper) -> None:
    parent_remote.close()
    venv = DummyVecEnv(fns_wrapper.var)
    try:
        while True:
            cmd, data = remote.recv()
            if cmd == "step":
                remote.send(venv.step(data))
            elif cmd == "reset":
                seed, options = data
                if seed is not None:
                    venv.seed(seed)  # consecutive seeds seed, seed + 1, … as the parent's slice has them
                venv.set_options(options)
                remote.send((venv.reset(), venv.reset_infos))
            elif cmd == "call":
                name, args, kwargs, indices = data
                remote.send(getattr(venv, name)(*args, indices=indices, **kwargs))
            elif cmd == "spaces":
                remote.send((venv.observation_space, venv.action_space))
            elif cmd == "close":
                break
            else:
                raise NotImplementedError(f"worker command {cmd!r}")
    except KeyboardInterrupt:
        pass
    finally:
        venv.close()
        remote.close()


class WorkerVecEnv(VecEnv):
    """``len(env_fns)`` envs split over ``n_workers`` processes (default: the CPUs this process may use).

    Env ``i`` lives in the worker whose slice holds it; seeds, options, attributes and methods are routed
    there, so PPO sees the same VecEnv as with ``SubprocVecEnv`` (auto-reset, ``terminal_observation``).
    """

    def __init__(self, env_fns: Sequence[Callable[[], gym.Env]], n_workers: int | None = None,
                 start_method: str | None = None):
        if not env_fns:
            raise ValueError("WorkerVecEnv needs at least one env")
        cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
        n_workers = max(1, min(n_workers or cpus, len(env_fns)))
        self.slices = [s for s in np.array_split(np.arange(len(env_fns)), n_workers)]
        if start_method is None:  # fork is unsafe with the learner's threads
            start_method = "forkserver" if "forkserver" in mp.get_all_start_methods() else "spawn"
        ctx = mp.get_context(start_method)
        self.remotes, self.processes = [], []
        for sl in self.slices:
            remote, work_remote = ctx.Pipe()
            proc = ctx.Process(target=_worker, daemon=True,
                               args=(work_remote, remote, CloudpickleWrapper([env_fns[i] for i in sl])))
            proc.start()
            work_remote.close()
            self.remotes.append(remote)
            self.processes.append(proc)
        self.remotes[0].send(("spaces", None))
        obs_space, act_space = self.remotes[0].recv()
        self.waiting = False
        self.closed = False
        super().__init__(len(env_fns), obs_space, act_space)

    def _join(self, parts: list) -> Any:
        if isinstance(parts[0], dict):
            return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
        return np.concatenate(parts)

    def step_async(self, actions: np.ndarray) -> None:
        for remote, sl in zip(self.remotes, self.slices, strict=True):
            remote.send(("step", actions[sl[0]:sl[-1] + 1]))
        self.waiting = True

    def step_wait(self) -> VecEnvStepReturn:
        results = [remote.recv() for remote in self.remotes]
        self.waiting = False
        obs, rews, dones, infos = zip(*results, strict=True)
        return self._join(list(obs)), np.concatenate(rews), np.concatenate(dones), [i for part in infos for i in part]

    def reset(self):
        for remote, sl in zip(self.remotes, self.slices, strict=True):
            remote.send(("reset", (self._seeds[sl[0]], [self._options[i] for i in sl])))
        results = [remote.recv() for remote in self.remotes]
        obs, infos = zip(*results, strict=True)
        self.reset_infos = [i for part in infos for i in part]
        self._reset_seeds()
        self._reset_options()
        return self._join(list(obs))

    def close(self) -> None:
        if self.closed:
            return
        if self.waiting:
            for remote in self.remotes:
                remote.recv()
        for remote in self.remotes:
            remote.send(("close", None))
        for proc in self.processes:
            proc.join()
        self.closed = True

    def _call(self, name: str, args: tuple, kwargs: dict, indices: VecEnvIndices) -> list[Any]:
        wanted = list(self._get_indices(indices))
        asked = []
        for remote, sl in zip(self.remotes, self.slices, strict=True):
            local = [i - sl[0] for i in wanted if sl[0] <= i <= sl[-1]]
            if local:
                remote.send(("call", (name, args, kwargs, local)))
                asked.append((remote, [i for i in wanted if sl[0] <= i <= sl[-1]]))
        by_index: dict[int, Any] = {}
        for remote, global_ids in asked:
            got = remote.recv()  # set_attr answers None
            by_index.update(zip(global_ids, [None] * len(global_ids) if got is None else got, strict=True))
        return [by_index[i] for i in wanted]

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        return self._call("get_attr", (attr_name,), {}, indices)

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        self._call("set_attr", (attr_name, value), {}, indices)

    def env_method(self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs) -> list[Any]:
        return self._call("env_method", (method_name, *method_args), method_kwargs, indices)

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        return self._call("env_is_wrapped", (wrapper_class,), {}, indices)
