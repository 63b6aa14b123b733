"""rsl-rl ``VecEnv`` over many pursuit worlds, agents flattened into rows, across processes.

Rows are ``worlds x pursuers``: every pursuer of every world is one rsl-rl environment, so
the parameter-shared actor sees one pursuer per row (MAPPO). The number of rows stays fixed
while the curriculum grows the team: 24 rows are 12 worlds of 2, 8 of 3 or 6 of 4.

Observation groups: ``psto`` (rows, 2, 6, 120) and ``proprio`` (rows, 12) for the actor,
``critic`` (rows, GLOBAL_STATE_DIM) the agent-relative privileged state. Every row of a world
gets the world's shared reward. ``step`` resets finished worlds itself; ``extras`` carries
``time_outs`` (episodes cut by the time limit, bootstrapped by PPO) and ``log`` (outcome rates,
capture time, reward terms of the episodes that finished, and the curriculum stage).

Worlds live in worker processes (``num_workers``; 0 runs them in this process), each stepping
its share of worlds in turn; actions go out and observations come back through pipes.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import traceback
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from rsl_rl.env import VecEnv
from tensordict import TensorDict

from psto_mj.training.curriculum import Curriculum, Stage


@dataclass
class _WorldSpec:
    seed: int
    team: int


class _Worlds:
    """A block of worlds stepped sequentially (inside a worker process or in-process)."""

    def __init__(self, specs: list[_WorldSpec], overrides: dict[str, Any]) -> None:
        from psto_mj.tasks import make_env  # workers import MuJoCo, not the training stack

        self.envs, self.rngs = [], []
        for spec in specs:
            self.envs.append(make_env(num_pursuers=spec.team, seed=spec.seed, **overrides))
            self.rngs.append(np.random.default_rng(spec.seed + 7919))
        self.team = specs[0].team if specs else 0
        self.timesteps = []
        self.returns = np.zeros(len(self.envs))

    def reset(self, stage: Stage) -> dict[str, np.ndarray]:
        self.timesteps = [self._reset(i, stage) for i in range(len(self.envs))]
        self.returns[:] = 0.0
        return self._stack(self.timesteps)

    def _reset(self, i: int, stage: Stage):
        env = self.envs[i]
        env.task.configure_episodes(**stage.sample(self.rngs[i]))
        return env.reset()

    def step(self, actions: np.ndarray, stage: Stage) -> tuple[dict[str, np.ndarray], list[dict]]:
        n = self.team
        rewards = np.zeros(len(self.envs), np.float32)
        dones = np.zeros(len(self.envs), bool)
        timeouts = np.zeros(len(self.envs), bool)
        finished = []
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
                        **task.episode_terms,
                    }
                )
                self.returns[i] = 0.0
                ts = self._reset(i, stage)
            self.timesteps[i] = ts
        out = self._stack(self.timesteps)
        out.update(reward=rewards, done=dones, timeout=timeouts)
        return out, finished

    @staticmethod
    def _stack(timesteps) -> dict[str, np.ndarray]:
        obs = [ts.observation for ts in timesteps]
        return {
            "psto": np.concatenate([o["psto"] for o in obs]),
            "proprio": np.concatenate([o["proprio"] for o in obs]),
            "critic": np.concatenate([o["global_state"] for o in obs]),
        }

    def close(self) -> None:
        for env in self.envs:
            env.close()


def _worker(conn, overrides: dict[str, Any]) -> None:
    torch.set_num_threads(1)
    worlds = None
    try:
        while True:
            cmd, payload = conn.recv()
            if cmd == "build":
                if worlds is not None:
                    worlds.close()
                specs, stage = payload
                worlds = _Worlds(specs, overrides)
                conn.send(("ok", worlds.reset(stage)))
            elif cmd == "step":
                actions, stage = payload
                conn.send(("ok", worlds.step(actions, stage)))
            elif cmd == "close":
                if worlds is not None:
                    worlds.close()
                conn.send(("ok", None))
                return
    except Exception:  # report, so the trainer fails with the worker's traceback
        conn.send(("error", traceback.format_exc()))


class PursuitVecEnv(VecEnv):
    """The pursuit task as an rsl-rl ``VecEnv``.

    Args:
        num_envs: rows (worlds x pursuers); must be divisible by every team size of the curriculum.
        curriculum: stages and their bookkeeping (its state is checkpointed by the trainer).
        overrides: TaskConfig overrides for every world (e.g. randomisation on).
        num_workers: worker processes (0: in this process).
        seed: base seed; world ``k`` of a build gets its own seed from it.
        max_episode_steps: the task's time limit in policy steps (for rsl-rl bookkeeping).
    """

    def __init__(
        self,
        num_envs: int,
        curriculum: Curriculum,
        overrides: dict[str, Any] | None = None,
        num_workers: int = 2,
        seed: int = 0,
        max_episode_steps: int = 300,
    ) -> None:
        lcm = int(np.lcm.reduce(curriculum.team_sizes))
        if num_envs < 1 or num_envs % lcm:
            hint = lcm * max(1, round(num_envs / lcm))
            raise ValueError(
                f"num_envs={num_envs} must be a positive multiple of {lcm}: rows are worlds x pursuers "
                f"and the curriculum uses team sizes {curriculum.team_sizes}; try {hint}"
            )
        self.num_envs = num_envs
        self.num_actions = 2
        self.max_episode_length = max_episode_steps
        self.device = "cpu"
        self.cfg = {"num_envs": num_envs, "overrides": overrides or {}, "seed": seed}
        self.curriculum = curriculum
        self.overrides = dict(overrides or {})
        self.overrides.setdefault("episode_steps", max_episode_steps)
        self.seed = seed
        self.episode_length_buf = torch.zeros(num_envs, dtype=torch.long)
        self._finished: list[dict] = []
        self._builds = 0
        self._workers: list[tuple[Any, Any]] = []
        self._local: _Worlds | None = None
        self.num_workers = num_workers
        if num_workers > 0:
            ctx = mp.get_context("spawn")
            for _ in range(num_workers):
                parent, child = ctx.Pipe()
                proc = ctx.Process(target=_worker, args=(child, self.overrides), daemon=True)
                proc.start()
                self._workers.append((parent, proc))
        self._build()

    # ---------------------------------------------------------------- building
    def _build(self) -> None:
        """(Re)create the worlds for the current stage's team size, and reset them."""
        stage = self.curriculum.current
        self.team = stage.team_size
        self.num_worlds = self.num_envs // self.team
        specs = [
            _WorldSpec(seed=(self.seed * 1_000_003 + self._builds * 10_007 + w) % 2**31, team=self.team)
            for w in range(self.num_worlds)
        ]
        self._builds += 1
        if self._workers:
            chunks = np.array_split(np.arange(self.num_worlds), len(self._workers))
            self._chunks = [c for c in chunks]
            for (conn, _), idx in zip(self._workers, self._chunks):
                conn.send(("build", ([specs[i] for i in idx], stage)))
            parts = [self._receive(conn) for conn, _ in self._workers]
        else:
            if self._local is not None:
                self._local.close()
            self._chunks = [np.arange(self.num_worlds)]
            self._local = _Worlds(specs, self.overrides)
            parts = [self._local.reset(stage)]
        self._obs = self._to_tensordict(parts)
        self.episode_length_buf.zero_()

    @staticmethod
    def _receive(conn):
        status, payload = conn.recv()
        if status == "error":
            raise RuntimeError(f"a simulation worker failed:\n{payload}")
        return payload

    def _to_tensordict(self, parts: list[dict[str, np.ndarray]]) -> TensorDict:
        cat = {k: np.concatenate([p[k] for p in parts]) for k in ("psto", "proprio", "critic")}
        return TensorDict({k: torch.from_numpy(v) for k, v in cat.items()}, batch_size=[self.num_envs])

    # ---------------------------------------------------------------- VecEnv API
    def get_observations(self) -> TensorDict:
        return self._obs

    def step(self, actions: torch.Tensor) -> tuple[TensorDict, torch.Tensor, torch.Tensor, dict]:
        acts = actions.detach().cpu().numpy().astype(np.float64)
        stage = self.curriculum.current
        n = self.team
        if self._workers:
            for (conn, _), idx in zip(self._workers, self._chunks):
                conn.send(("step", (acts[idx[0] * n : (idx[-1] + 1) * n] if len(idx) else acts[:0], stage)))
            results = [self._receive(conn) for conn, _ in self._workers]
        else:
            results = [self._local.step(acts, stage)]
        parts = [r[0] for r in results]
        finished = [ep for r in results for ep in r[1]]
        obs = self._to_tensordict(parts)
        per_row = lambda key: np.repeat(np.concatenate([p[key] for p in parts]), n)  # noqa: E731
        rewards = torch.from_numpy(per_row("reward").astype(np.float32))
        dones = torch.from_numpy(per_row("done"))
        time_outs = torch.from_numpy(per_row("timeout"))
        self.episode_length_buf += 1
        self.episode_length_buf[dones] = 0
        extras: dict[str, Any] = {"time_outs": time_outs, "log": self._episode_log(finished)}
        self._finished += finished

        if finished and self.curriculum.record([ep["outcome"] == "capture" for ep in finished]):
            extras["log"]["Curriculum/advanced"] = torch.tensor([1.0])
            if self.curriculum.current.team_size != n:
                # A new team size needs new worlds: end every episode here (as time-outs, so the
                # values bootstrap instead of reading as terminal failures).
                self._build()
                obs = self._obs
                dones = torch.ones(self.num_envs, dtype=torch.bool)
                time_outs = torch.ones(self.num_envs, dtype=torch.bool)
                extras["time_outs"] = time_outs
        self._obs = obs
        return obs, rewards, dones.to(torch.long), extras

    def pop_finished(self) -> list[dict]:
        """The episodes that ended since the last call (outcome, steps, return, reward terms)."""
        out, self._finished = self._finished, []
        return out

    def _episode_log(self, finished: list[dict]) -> dict[str, torch.Tensor]:
        log: dict[str, torch.Tensor] = {
            "Curriculum/stage": torch.tensor([float(self.curriculum.stage)]),
            "Curriculum/success_rate": torch.tensor([self.curriculum.success_rate]),
        }
        if not finished:
            return log
        outcomes = [ep["outcome"] for ep in finished]
        for name in ("capture", "collision", "escape", "timeout", "error"):
            log[f"Outcome/{name}"] = torch.tensor([float(o == name) for o in outcomes])
        times = [ep["steps"] for ep in finished if ep["outcome"] == "capture"]
        if times:
            log["Outcome/capture_time"] = torch.tensor(times, dtype=torch.float32)
        for key in finished[0]:
            if key.startswith("reward/"):
                log["Reward/" + key[7:]] = torch.tensor([ep[key] for ep in finished], dtype=torch.float32)
        return log

    def close(self) -> None:
        for conn, proc in self._workers:
            try:
                conn.send(("close", None))
                conn.recv()
            except (BrokenPipeError, EOFError):
                pass
            proc.join(timeout=5)
            if proc.is_alive():
                proc.terminate()
        self._workers = []
        if self._local is not None:
            self._local.close()
            self._local = None


def default_num_workers() -> int:
    """One simulation worker per core, leaving the learner a share (at least 1)."""
    return max(1, (os.cpu_count() or 2))
