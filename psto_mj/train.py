"""Train the PSTO policy with MAPPO on rsl-rl: ``python -m psto_mj.train --help``.

    python -m psto_mj.train --preset smoke --out runs/smoke          # minutes, checks the pipeline
    python -m psto_mj.train --preset default --out runs/default      # learns on a laptop CPU
    python -m psto_mj.train --resume runs/default                    # continue where it stopped
    python -m psto_mj.train --resume runs/default/model_150.pt --stage 4 --out runs/r14
                                                     # continue in curriculum stage 4 instead
    python -m psto_mj.train --preset teacher --out runs/teacher     # privileged-state teacher (PPO)
    python -m psto_mj.train --preset teacher_sac --out runs/teacher_sac   # the same on SAC
    python -m psto_mj.train --preset student --teacher runs/teacher/latest.pt --out runs/student
                                                     # distil it into the PSTO actor (DAgger)
    python -m psto_mj.train --preset finetune --init psto_mj/data/psto_policy.pt --out runs/finetune
                                                     # PPO from a distilled student's weights

A run directory holds ``config.json`` (the resolved configuration), ``progress.csv`` (one row
per iteration), TensorBoard event files, checkpoints ``model_<iteration>.pt`` and
``latest.pt`` (written atomically after every iteration: a killed run loses at most one),
``policy.onnx`` (the final actor, with the encoder configuration in its metadata) and
``learning_curve.png``.

Scale-out: simulation runs in ``--workers`` processes on one machine, or with ``--backend ray``
in that many Ray actors on a cluster (``--ray-address HOST:PORT``; default a local Ray
instance), the learner staying in this process: same seed and workers, same run. A worker
that dies is restarted with new worlds and the run goes on (a warning says so). Across GPUs,
launch with ``torchrun --nproc-per-node G -m psto_mj.train ...``: rsl-rl's NCCL data-parallel
PPO runs one learner per GPU (device ``cuda:$LOCAL_RANK``), every rank simulates its own
worlds with a seed offset by its rank, and only rank 0 writes logs and checkpoints.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from pathlib import Path
from typing import Any

from psto_mj.cli import fail
from psto_mj.training.threads import passive_openmp

# The names this module defined before training moved into psto_mj.training, loaded on first use:
# importing the command line must not import torch before main() has set the OpenMP policy.
_MOVED = {
    "BEFORE_OPTION": "psto_mj.training.config",
    "PRESETS": "psto_mj.training.config",
    "TUPLE_FIELDS": "psto_mj.training.config",
    "TrainConfig": "psto_mj.training.config",
    "config_from_checkpoint": "psto_mj.training.config",
    "make_config": "psto_mj.training.config",
    "parse_settings": "psto_mj.training.config",
    "load_checkpoint": "psto_mj.training.checkpoints",
    "PursuitPPO": "psto_mj.training.algorithms",
    "PursuitRunner": "psto_mj.training.runner",
    "TrainingRun": "psto_mj.training.runner",
    "train": "psto_mj.training.runner",
    "PROGRESS_FIELDS": "psto_mj.training.progress",
    "plot_learning_curve": "psto_mj.training.progress",
    "plot_progress": "psto_mj.training.progress",
}

__all__ = ["main", *_MOVED]


def __getattr__(name: str) -> Any:
    if name in _MOVED:
        return getattr(importlib.import_module(_MOVED[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def main(argv: list[str] | None = None) -> int:
    passive_openmp()  # first: the imports below load torch, and OpenMP with it
    from psto_mj.evaluation.cluster import require_ray
    from psto_mj.evaluation.parallel import BACKENDS
    from psto_mj.policies.learned import PolicyLoadError
    from psto_mj.training.checkpoints import load_checkpoint, read_init_actor, read_teacher, resume_config
    from psto_mj.training.config import PRESETS, make_config, parse_settings
    from psto_mj.training.runner import read_rows, train

    parser = argparse.ArgumentParser(
        prog="python -m psto_mj.train",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--preset", default=None, help=f"one of {', '.join(PRESETS)} (default: default)")
    parser.add_argument("--out", default=None, help="run directory (default: runs/<preset>)")
    parser.add_argument("--resume", default=None, help="checkpoint or run directory to continue from")
    parser.add_argument("--seed", type=int, default=None, help="seed (default: 0)")
    parser.add_argument(
        "--num-envs", type=int, default=None, help="agent rows (worlds x pursuers), multiple of 12"
    )
    parser.add_argument("--iterations", type=int, default=None, help="total iterations")
    parser.add_argument(
        "--teacher",
        default=None,
        metavar="PATH",
        help="the teacher policy of a distillation run (--preset student)",
    )
    parser.add_argument(
        "--init",
        default=None,
        metavar="PATH",
        help="start a new run's actor (a student's weights) from this policy file, e.g. "
        "psto_mj/data/psto_policy.pt (replaces the warm start; with --set bc_dagger=N its DAgger "
        "rounds start from this actor)",
    )
    parser.add_argument("--workers", type=int, default=None, help="simulation processes (0: in-process)")
    parser.add_argument(
        "--backend",
        choices=BACKENDS,
        default=None,
        help="where the simulation workers run: processes here, or Ray actors (pip install "
        "psto_mj[ray]); the learner stays in this process (default: local, or the checkpoint's)",
    )
    parser.add_argument(
        "--ray-address",
        default=None,
        metavar="HOST:PORT",
        help="with --backend ray: the cluster's head (ray start --head), or auto "
        "(default: start a local Ray instance with --workers CPUs)",
    )
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="any TrainConfig field, e.g. --set schedule=fixed --set learning_rate=1e-4 (repeatable)",
    )
    parser.add_argument(
        "--stage",
        type=int,
        default=None,
        metavar="N",
        help="curriculum stage (0-based) to continue or start in, with an empty success history "
        "(default: the checkpoint's stage and history; stage 0 for a new run)",
    )
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    args = parser.parse_args(argv)
    resume = teacher = init = rows = None
    try:
        flags = {
            "seed": args.seed,
            "num_envs": args.num_envs,
            "iterations": args.iterations,
            "workers": args.workers,
            "teacher_checkpoint": args.teacher,
            "init_actor": args.init,
            "backend": args.backend,
            "ray_address": args.ray_address,
        }
        overrides = {**parse_settings(args.set), **{k: v for k, v in flags.items() if v is not None}}
        if args.resume:
            resume, ckpt = load_checkpoint(args.resume)
            cfg = resume_config(resume, preset=args.preset, **overrides)
            out = Path(args.out) if args.out else ckpt.parent
        else:
            cfg = make_config(args.preset or "default", **overrides)
            out = Path(args.out) if args.out else Path("runs") / cfg.preset
        if cfg.algorithm == "distillation":
            teacher = read_teacher(cfg.teacher_checkpoint)  # a missing or broken teacher fails here
        if cfg.init_actor and resume is None:
            init = read_init_actor(cfg.init_actor, cfg.actor)  # a missing or foreign actor fails here
        if cfg.bc_rows and resume is None:
            rows = read_rows(cfg)  # a missing or foreign demonstrations file fails here
        if args.ray_address and cfg.backend != "ray":
            raise ValueError("--ray-address: only with --backend ray")
        if cfg.backend == "ray":
            require_ray()
    except (ValueError, PolicyLoadError, ImportError, FileNotFoundError) as err:
        fail(parser, str(err))
    if args.stage is not None and not 0 <= args.stage < len(cfg.stages):
        fail(
            parser,
            f"--stage must be in [0, {len(cfg.stages) - 1}] (the curriculum's stages), got {args.stage}",
        )
    try:
        onnx_path = train(
            cfg, out, resume, quiet=args.quiet, stage=args.stage, teacher=teacher, init=init, rows=rows
        )
    except ConnectionError as err:  # Ray's head not reachable
        fail(parser, f"--ray-address: {err}")
    print(f"{out}: checkpoint latest.pt, policy {onnx_path.name}, curve learning_curve.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
