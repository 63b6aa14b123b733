"""The simulation workers behind :class:`~psto_mj.training.vecenv.PursuitVecEnv`.

A worker holds a block of worlds (:class:`Worlds`) and answers two commands, ``build`` (new
worlds, reset) and ``step``; :class:`WorkerServer` is what it does with them, the same code
in every kind of worker. :func:`start_worker` gives the trainer a handle to one: in this
process, a "spawn" process on this machine (a pipe carries commands and replies), or a Ray
actor on a cluster. A handle's :meth:`result` raises :class:`WorkerDied` when its process is
gone (killed, out of memory, a lost node), so that the trainer can replace it; an exception
inside a worker is a bug and fails the run with the worker's traceback.
"""

from __future__ import annotations

import contextlib
import functools
import multiprocessing as mp
import os
import traceback
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import torch

from psto_mj.evaluation.parallel import Backend
from psto_mj.policies.base import GROUP_KEYS
from psto_mj.training.curriculum import StageMix


class WorkerDied(RuntimeError):
    """A simulation worker's process is gone; its worlds with it."""


@dataclass
class WorldSpec:
    seed: int
    team: int


class Worlds:
    """A block of worlds stepped sequentially (inside a worker or in the trainer's process)."""

    def __init__(self, specs: list[WorldSpec], overrides: dict[str, Any]) -> None:
        from psto_mj.tasks import make_env  # workers import MuJoCo, not the training stack

        self.envs, self.rngs = [], []
        for spec in specs:
            self.envs.append(make_env(num_pursuers=spec.team, seed=spec.seed, **overrides))
            self.rngs.append(np.random.default_rng(spec.seed + 7919))
        self.team = specs[0].team if specs else 0
        self.timesteps = []
        self.returns = np.zeros(len(self.envs))
        self.replayed = np.zeros(len(self.envs), bool)

    def reset(self, stage: StageMix) -> dict[str, np.ndarray]:
        self.timesteps = [self._reset(i, stage) for i in range(len(self.envs))]
        self.returns[:] = 0.0
        return self._stack(self.timesteps)

    def _reset(self, i: int, stage: StageMix):
        env = self.envs[i]
        conditions, self.replayed[i] = stage.sample(self.rngs[i])
        env.task.configure_episodes(**conditions)
        return env.reset()

    def step(self, actions: np.ndarray, stage: StageMix) -> tuple[dict[str, np.ndarray], list[dict]]:
        n = self.team
        rewards = np.zeros(len(self.envs), np.float32)
        dones = np.zeros(len(self.envs), bool)
        timeouts = np.zeros(len(self.envs), bool)
        finished, last = [], []
        for i, env in enumerate(self.envs):
            ts = env.step(actions[i * n : (i + 1) * n])
            rewards[i] = ts.reward
            self.returns[i] += ts.reward
            if ts.last():
                task = env.task
                dones[i] = True
                timeouts[i] = task.outcome == "timeout"
                finished.append(
                    {
                        "outcome": task.outcome,
                        "steps": task.step_count,
                        "return": float(self.returns[i]),
                        "replayed": bool(self.replayed[i]),
                        **task.episode_terms,
                    }
                )
                self.returns[i] = 0.0
                last.append(ts)
                ts = self._reset(i, stage)
            self.timesteps[i] = ts
        out = self._stack(self.timesteps)
        out.update(reward=rewards, done=dones, timeout=timeouts)
        if last:  # what the finished worlds ended on, in world order (off-policy learners bootstrap from it)
            out["final"] = self._stack(last)
        return out, finished

    @staticmethod
    def _stack(timesteps) -> dict[str, np.ndarray]:
        obs = [ts.observation for ts in timesteps]
        return {group: np.concatenate([o[key] for o in obs]) for group, key in GROUP_KEYS.items()}

    def close(self) -> None:
        for env in self.envs:
            env.close()


class WorkerServer:
    """What a worker does with a command: ``build`` ``(specs, stage)`` -> the first observations,
    ``step`` ``(actions, stage)`` -> (observations, rewards and ends; finished episodes),
    ``close``. A Ray actor is this class; a worker process runs it behind its pipe."""

    def __init__(self, overrides: dict[str, Any], threads: int | None = 1) -> None:
        if threads is not None:
            torch.set_num_threads(threads)  # one worker per core already
        self.overrides = overrides
        self.worlds: Worlds | None = None

    def pid(self) -> int:
        return os.getpid()

    def call(self, cmd: str, payload: Any) -> Any:
        if cmd == "build":
            self.close()
            specs, stage = payload
            self.worlds = Worlds(specs, self.overrides)
            return self.worlds.reset(stage)
        if cmd == "step":
            assert self.worlds is not None, "step before build"
            return self.worlds.step(*payload)
        if cmd == "close":
            return self.close()
        raise ValueError(f"unknown worker command {cmd!r}")

    def close(self) -> None:
        if self.worlds is not None:
            self.worlds.close()
            self.worlds = None


class WorkerHandle(Protocol):
    """The trainer's side of a worker: ``submit`` a command, then take its ``result``."""

    pid: int

    def submit(self, cmd: str, payload: Any) -> None: ...

    def result(self) -> Any: ...

    def close(self) -> None: ...


class InProcessWorker:
    """Worlds in the trainer's process (``workers=0``): a command runs when submitted."""

    def __init__(self, overrides: dict[str, Any]) -> None:
        self.server = WorkerServer(overrides, threads=None)  # the trainer's threads stay as they are
        self.pid = os.getpid()
        self._out: Any = None

    def submit(self, cmd: str, payload: Any) -> None:
        self._out = self.server.call(cmd, payload)

    def result(self) -> Any:
        out, self._out = self._out, None
        return out

    def close(self) -> None:
        self.server.close()


def _serve(conn, overrides: dict[str, Any]) -> None:
    """A worker process: :class:`WorkerServer` behind a pipe."""
    server = WorkerServer(overrides)
    try:
        while True:
            cmd, payload = conn.recv()
            conn.send(("ok", server.call(cmd, payload)))
            if cmd == "close":
                return
    except Exception:  # report, so the trainer fails with the worker's traceback
        conn.send(("error", traceback.format_exc()))


class ProcessWorker:
    """A "spawn" process on this machine (a fresh interpreter: safe with MuJoCo and numba)."""

    _PIPE_ERRORS = (EOFError, BrokenPipeError, ConnectionResetError, OSError)

    def __init__(self, overrides: dict[str, Any]) -> None:
        ctx = mp.get_context("spawn")
        self.conn, child = ctx.Pipe()
        self.proc = ctx.Process(target=_serve, args=(child, overrides), daemon=True)
        self.proc.start()
        child.close()  # the worker holds the other end: its death then ends the pipe here
        self.pid = self.proc.pid
        self._lost: str | None = None

    def submit(self, cmd: str, payload: Any) -> None:
        try:
            self.conn.send((cmd, payload))
        except self._PIPE_ERRORS as err:
            self._lost = f"{type(err).__name__} on send"

    def result(self) -> Any:
        if self._lost is None:
            try:
                status, payload = self.conn.recv()
            except self._PIPE_ERRORS as err:
                self._lost = f"{type(err).__name__} on receive"
            else:
                if status == "error":
                    raise RuntimeError(f"a simulation worker failed:\n{payload}")
                return payload
        self.proc.join(timeout=5)
        raise WorkerDied(f"process {self.pid} ended (exit code {self.proc.exitcode}; {self._lost})")

    def close(self) -> None:
        if self._lost is None and self.proc.is_alive():
            try:
                self.conn.send(("close", None))
                self.conn.recv()
            except self._PIPE_ERRORS:
                pass
        self.proc.join(timeout=5)
        if self.proc.is_alive():
            self.proc.terminate()
        self.conn.close()


@functools.cache
def _actor_class() -> Any:
    import ray

    return ray.remote(num_cpus=1, max_restarts=0, max_task_retries=0)(WorkerServer)


class RayWorker:
    """A Ray actor (1 CPU) on the cluster; a dead actor is replaced by the trainer, not by Ray,
    which could only rebuild an actor without its worlds."""

    def __init__(self, overrides: dict[str, Any]) -> None:
        import ray

        self._ray = ray
        self.actor = _actor_class().remote(overrides)
        self._pid: int | None = None
        self._ref: Any = None

    @property
    def pid(self) -> int:
        """The actor's process id (on its node)."""
        if self._pid is None:
            self._pid = self._ray.get(self.actor.pid.remote())
        return self._pid

    def submit(self, cmd: str, payload: Any) -> None:
        self._ref = self.actor.call.remote(cmd, payload)

    def result(self) -> Any:
        from ray.exceptions import RayActorError, RayTaskError

        ref, self._ref = self._ref, None
        try:
            return self._ray.get(ref)
        except RayActorError as err:
            raise WorkerDied(f"Ray actor {self._pid or '?'} died ({type(err).__name__})") from err
        except RayTaskError as err:
            raise RuntimeError(f"a simulation worker failed:\n{err}") from err

    def close(self) -> None:
        from ray.exceptions import RayError

        with contextlib.suppress(RayError):  # a dead actor has nothing to close
            self._ray.get(self.actor.call.remote("close", None), timeout=5)
        self._ray.kill(self.actor)


def start_worker(backend: Backend, overrides: dict[str, Any], in_process: bool = False) -> WorkerHandle:
    """A new worker of ``backend`` (``in_process``: worlds in this process, whatever the backend)."""
    if in_process:
        return InProcessWorker(overrides)
    return RayWorker(overrides) if backend.is_ray else ProcessWorker(overrides)
