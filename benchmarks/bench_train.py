"""Training throughput in agent-steps per second, collection and learning separately, for the
student and the teacher, on each backend.

``python benchmarks/bench_train.py [--num-envs 48] [--workers 2] [--steps 64] [--rounds 3]
[--repeats 2] [--backends local,ray] [--teacher checkpoints/teacher/model_375.pt]``

- student: the full simulation (LiDAR, link, PSTO; ``--preset student``), learning is rsl-rl's
  DAgger distillation update from the frozen ``--teacher``;
- teacher: the privileged-state worlds (perception off; ``--preset teacher``), learning is PPO.

Each configuration runs rsl-rl's own loop (:class:`~psto_mj.training.runner.TrainingRun`) for
``rounds + 1`` iterations on ``--workers`` simulation workers, local processes or Ray actors
(one local Ray instance of ``--workers`` CPUs, started before the timing), and times each
iteration's collection (rollout) and learning (the update); the first iteration warms up.
Configurations alternate ``--repeats`` times, so a slow spell of the shared machine lands on
all of them; the table gives medians over iterations and repeats. Per agent-step: one pursuer,
one policy step.
"""

from __future__ import annotations

import argparse
import contextlib
import statistics
import time
import warnings

from psto_mj.training.config import make_config
from psto_mj.training.runner import TrainingRun

ACTORS = ("student", "teacher")
LABELS = {"student": "student (LiDAR on; distillation)", "teacher": "teacher (perception off; PPO)"}


def _measure(actor: str, backend: str, args: argparse.Namespace) -> list[tuple[float, float]]:
    """(collection s, learning s) of each timed iteration."""
    extra = {"teacher_checkpoint": args.teacher} if actor == "student" else {}
    cfg = make_config(
        actor,
        num_envs=args.num_envs,
        workers=args.workers,
        backend=backend,
        steps_per_env=args.steps,
        iterations=args.rounds + 1,
        bc_episodes=0,
        **extra,
    )
    times: list[tuple[float, float]] = []
    last = [0.0]

    def lap(runner, *_: object) -> None:  # after each iteration: rollout + update since the last
        now = time.perf_counter()
        learn = runner.alg.update_seconds
        times.append((now - last[0] - learn, learn))
        last[0] = now

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        run = TrainingRun(cfg, None, quiet=True)  # no run directory: no checkpoint writes timed
        run.runner.iteration_callbacks.append(lap)
        try:
            last[0] = time.perf_counter()
            run.learn(args.rounds + 1)
        finally:
            run.close()
    return times[1:]  # the first iteration warms up (first calls, allocations)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--num-envs", type=int, default=48)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--steps", type=int, default=64)
    parser.add_argument("--rounds", type=int, default=3, help="timed iterations per configuration")
    parser.add_argument("--repeats", type=int, default=2, help="alternations of all configurations")
    parser.add_argument("--backends", default="local,ray")
    parser.add_argument("--teacher", default="checkpoints/teacher/model_375.pt", help="the student's teacher")
    args = parser.parse_args()
    backends = args.backends.split(",")

    with contextlib.ExitStack() as stack:
        ray_start = None
        if "ray" in backends:
            from psto_mj.evaluation.cluster import session

            t0 = time.perf_counter()
            stack.enter_context(session(None, args.workers))
            ray_start = time.perf_counter() - t0
        times: dict[tuple[str, str], list[tuple[float, float]]] = {}
        for _ in range(args.repeats):
            for actor in ACTORS:
                for backend in backends:
                    times.setdefault((actor, backend), []).extend(_measure(actor, backend, args))

    samples = args.num_envs * args.steps
    print(
        f"{args.num_envs} rows, {args.steps} steps per iteration ({samples} agent-steps), "
        f"{args.workers} simulation workers; medians of {args.rounds} x {args.repeats} iterations"
        + (f"; Ray start-up {ray_start:.1f} s (not in the table)" if ray_start is not None else "")
    )
    print("| actor (learning) | backend | collection s/it | collection agent-steps/s "
          "| learning s/it | learning agent-steps/s | total agent-steps/s |")  # fmt: skip
    print("|---|---|---|---|---|---|---|")
    for actor in ACTORS:
        for backend in backends:
            c = statistics.median(t[0] for t in times[(actor, backend)])
            lt = statistics.median(t[1] for t in times[(actor, backend)])
            what = (
                "student (LiDAR on; distillation)" if actor == "student" else "teacher (perception off; PPO)"
            )
            print(
                f"| {what} | {backend} | {c:.2f} | {samples / c:.0f} | {lt:.2f} | {samples / lt:.0f} "
                f"| {samples / (c + lt):.0f} |"
            )


if __name__ == "__main__":
    main()
