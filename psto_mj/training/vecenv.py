"""rsl-rl ``VecEnv`` over many pursuit worlds, agents flattened into rows, across processes.

Rows are ``worlds x pursuers``: every pursuer of every world is one rsl-rl environment, so
the parameter-shared actor sees one pursuer per row (MAPPO). The number of rows stays fixed
while the curriculum grows the team: 24 rows are 12 worlds of 2, 8 of 3 or 6 of 4.

Observation groups: ``psto`` (rows, 2, 6, 120) and ``proprio`` (rows, 12) for the actor,
``critic`` (rows, GLOBAL_STATE_DIM) the agent-relative privileged state, ``intent`` (rows, D) the
PSTO's predicted trajectories as a vector (the Separated-Input ablation's input). Every row of a world
gets the world's shared reward. ``step`` resets finished worlds itself; ``extras`` carries
``time_outs`` (episodes cut by the time limit, bootstrapped by PPO) and ``log`` (outcome rates,
capture time, reward terms of the episodes that finished, and the curriculum stage).

Worlds live in ``num_workers`` simulation workers (0 runs them in this process), each stepping
its share of worlds in turn (:mod:`psto_mj.training.workers`): processes of this machine, whose
actions and observations go through pipes, or with a Ray ``backend`` actors on a cluster. Same
seed and worker count, same worlds, same numbers, on either backend. A worker that dies is
replaced with a warning: its worlds start new episodes (their rows end as time-outs, so PPO
bootstraps them) and the run goes on.
"""

from __future__ import annotations

import contextlib
import os
import warnings
from typing import Any

import numpy as np
import torch
from rsl_rl.env import VecEnv
from tensordict import TensorDict

from psto_mj.evaluation.parallel import LOCAL, Backend
from psto_mj.policies.base import GROUP_KEYS
from psto_mj.training.curriculum import Curriculum
from psto_mj.training.workers import WorkerDied, WorkerHandle, WorldSpec, start_worker

MAX_RESTARTS = 8
"""Workers replaced in one run before it fails instead (a crash that repeats is not a fault)."""


class PursuitVecEnv(VecEnv):
    """The pursuit task as an rsl-rl ``VecEnv``.

    Args:
        num_envs: rows (worlds x pursuers); must be divisible by every team size of the curriculum.
        curriculum: stages and their bookkeeping (its state is checkpointed by the trainer).
        overrides: TaskConfig overrides for every world (e.g. randomisation on).
        num_workers: simulation workers (0: in this process).
        seed: base seed; world ``k`` of a build gets its own seed from it.
        max_episode_steps: the task's time limit in policy steps (for rsl-rl bookkeeping).
        backend: where the workers run (local processes, or Ray actors; a local Ray instance of
            ``num_workers`` CPUs is started if this process holds none, and stopped by :meth:`close`).
        bootstrap_time_limit: report the task's own time limit to rsl-rl as a time-out, whose
            value it bootstraps. Off, the time limit is a terminal state, which it is: the time
            is in the critic's observation and the limit pays its own penalty. rsl-rl
            bootstraps with the value of the last state itself, so with it on that value chases
            ``r + gamma V`` of itself, towards ``r / (1 - gamma)`` (measured: the critic of a
            state one step before the limit fell from -17 to -20 within 125 iterations, where
            the true value is about -5), and collisions come to look cheaper than waiting.
            Worlds rebuilt or restarted mid-episode are truncated and always bootstrap.
    """

    def __init__(
        self,
        num_envs: int,
        curriculum: Curriculum,
        overrides: dict[str, Any] | None = None,
        num_workers: int = 2,
        seed: int = 0,
        max_episode_steps: int = 300,
        backend: Backend = LOCAL,
        bootstrap_time_limit: bool = False,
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
        self.bootstrap_time_limit = bootstrap_time_limit
        self.cfg = {"num_envs": num_envs, "overrides": overrides or {}, "seed": seed}
        self.curriculum = curriculum
        self.overrides = dict(overrides or {})
        self.overrides.setdefault("episode_steps", max_episode_steps)
        self.seed = seed
        self.episode_length_buf = torch.zeros(num_envs, dtype=torch.long)
        self._finished: list[dict] = []
        self._builds = 0
        self.restarts = 0
        self.num_workers = num_workers
        self.backend = backend
        self._session = contextlib.ExitStack()
        self._workers: list[WorkerHandle] = []
        try:
            if backend.is_ray and num_workers > 0:
                from psto_mj.evaluation.cluster import session

                self._session.enter_context(session(backend.address, num_workers))
            self._workers = [self._start() for _ in range(max(1, num_workers))]
            self._build()
        except BaseException:
            self.close()
            raise

    # ---------------------------------------------------------------- workers
    def _start(self) -> WorkerHandle:
        return start_worker(self.backend, self.overrides, in_process=self.num_workers == 0)

    def _specs(self, worlds: np.ndarray) -> list[WorldSpec]:
        """The specs of ``worlds`` (indices) for a new build: every build gets new seeds."""
        build = self._builds
        self._builds += 1
        return [
            WorldSpec(seed=(self.seed * 1_000_003 + build * 10_007 + int(w)) % 2**31, team=self.team)
            for w in worlds
        ]

    def _gather(self, cmd: str, payloads: list[Any]) -> tuple[list[Any], list[int]]:
        """Send every worker its payload and collect the replies, in worker order; and the
        workers that died meanwhile, replaced (their reply: their new worlds' observations)."""
        for worker, payload in zip(self._workers, payloads):
            worker.submit(cmd, payload)
        replies, restarted = [], []
        for k, worker in enumerate(self._workers):
            try:
                replies.append(worker.result())
            except WorkerDied as err:
                replies.append(self._restart(k, err))
                restarted.append(k)
        return replies, restarted

    def _restart(self, k: int, err: WorkerDied) -> dict[str, np.ndarray]:
        """Replace dead worker ``k``: a new one with new worlds in its place, reset."""
        self.restarts += 1
        if self.restarts > MAX_RESTARTS:
            raise RuntimeError(f"simulation workers died {self.restarts} times; the last: {err}") from err
        idx = self._chunks[k]
        warnings.warn(
            f"simulation worker {k} died ({err}): restarted it; its {len(idx)} worlds start new "
            "episodes (the ones in progress are lost, their rows end as time-outs)",
            RuntimeWarning,
            stacklevel=4,
        )
        with contextlib.suppress(Exception):
            self._workers[k].close()
        self._workers[k] = worker = self._start()
        worker.submit("build", (self._specs(idx), self.curriculum.mix()))
        try:
            return worker.result()
        except WorkerDied as again:  # dying while it builds: not a passing fault
            message = f"a restarted simulation worker died while building its worlds: {again}"
            raise RuntimeError(message) from again

    # ---------------------------------------------------------------- building
    def _build(self) -> None:
        """(Re)create the worlds for the current stage's team size, and reset them."""
        stage = self.curriculum.mix()
        self.team = stage.team_size
        self.num_worlds = self.num_envs // self.team
        specs = self._specs(np.arange(self.num_worlds))
        self._chunks = np.array_split(np.arange(self.num_worlds), len(self._workers))
        parts, _ = self._gather("build", [([specs[i] for i in idx], stage) for idx in self._chunks])
        self._obs = self._to_tensordict(parts)
        self.episode_length_buf.zero_()

    def worker_pids(self) -> list[int]:
        """The simulation workers' process ids (this process's for ``num_workers=0``)."""
        return [w.pid for w in self._workers]

    def _to_tensordict(self, parts: list[dict[str, np.ndarray]]) -> TensorDict:
        cat = {k: np.concatenate([p[k] for p in parts]) for k in GROUP_KEYS}
        return TensorDict({k: torch.from_numpy(v) for k, v in cat.items()}, batch_size=[self.num_envs])

    # ---------------------------------------------------------------- VecEnv API
    def get_observations(self) -> TensorDict:
        return self._obs

    def step(self, actions: torch.Tensor) -> tuple[TensorDict, torch.Tensor, torch.Tensor, dict]:
        acts = actions.detach().cpu().numpy().astype(np.float64)
        stage = self.curriculum.mix()
        n = self.team
        payloads = [
            (acts[idx[0] * n : (idx[-1] + 1) * n] if len(idx) else acts[:0], stage) for idx in self._chunks
        ]
        results, restarted = self._gather("step", payloads)
        for k in restarted:  # fresh worlds: no reward, and their rows' episodes end here
            worlds = len(self._chunks[k])
            results[k] = (
                {
                    **results[k],
                    "reward": np.zeros(worlds, np.float32),
                    "done": np.ones(worlds, bool),
                    "timeout": np.ones(worlds, bool),
                },
                [],
            )
        parts = [r[0] for r in results]
        finished = [ep for r in results for ep in r[1]]
        obs = self._to_tensordict(parts)
        final_obs = self._final_obs(parts, obs)
        per_row = lambda key: np.repeat(np.concatenate([p[key] for p in parts]), n)  # noqa: E731
        rewards = torch.from_numpy(per_row("reward").astype(np.float32))
        dones = torch.from_numpy(per_row("done"))
        # Truncated rows bootstrap: restarted worlds always, the task's time limit only if asked.
        cut = [np.full(len(self._chunks[k]), k in restarted) for k in range(len(parts))]
        truncated = np.repeat(np.concatenate(cut), n)
        if self.bootstrap_time_limit:
            truncated |= per_row("timeout")
        time_outs = torch.from_numpy(truncated)
        self.episode_length_buf += 1
        self.episode_length_buf[dones] = 0
        extras: dict[str, Any] = {"time_outs": time_outs, "log": self._episode_log(finished)}
        if final_obs is not None:
            extras["final_obs"] = final_obs
        if restarted:
            extras["log"]["Workers/restarts"] = torch.tensor([float(self.restarts)])
        self._finished += finished

        # Episodes replayed from earlier stages do not count towards advancing.
        current = [ep["outcome"] == "capture" for ep in finished if not ep["replayed"]]
        if current and self.curriculum.record(current):
            extras["log"]["Curriculum/advanced"] = torch.tensor([1.0])
            if self.curriculum.current.team_size != n:
                # A new team size needs new worlds: end every episode here (as time-outs, so the
                # values bootstrap instead of reading as terminal failures).
                self._build()
                obs = self._obs
                dones = torch.ones(self.num_envs, dtype=torch.bool)
                time_outs = torch.ones(self.num_envs, dtype=torch.bool)
                extras["time_outs"] = time_outs
                # Every row ended on what this step showed it (its finished worlds: their last one).
                extras["final_obs"] = final_obs if final_obs is not None else self._to_tensordict(parts)
        self._obs = obs
        return obs, rewards, dones.to(torch.long), extras

    def _final_obs(self, parts: list[dict[str, np.ndarray]], obs: TensorDict) -> TensorDict | None:
        """``obs`` with the rows of worlds that finished this step showing the observation they
        ended on (rsl-rl's ``extras["final_obs"]``, what SAC bootstraps from), or None when no world
        finished. A restarted worker's rows keep their new worlds' observations."""
        if not any("final" in part for part in parts):
            return None
        final, first, n = obs.clone(), 0, self.team
        for part in parts:
            ended = np.flatnonzero(part["done"])
            if "final" in part:
                rows = torch.from_numpy(((first + ended)[:, None] * n + np.arange(n)).ravel())
                for group in GROUP_KEYS:
                    final[group][rows] = torch.from_numpy(part["final"][group])
            first += len(part["done"])
        return final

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
        for worker in self._workers:
            worker.close()
        self._workers = []
        self._session.close()  # a Ray instance this env started stops here


def default_num_workers() -> int:
    """One simulation worker per core, leaving the learner a share (at least 1)."""
    return max(1, (os.cpu_count() or 2))
