"""Continue a default-curriculum run at the evaluation's capture radius (how the shipped policy was made).

    python scripts/finetune_eval_radius.py --resume checkpoints/default/model_150.pt --out runs/exp_r14

The default curriculum's fourth stage (index 3: 0.8-1.2 m/s, capture radius 1.6 m) is dropped, so
a checkpoint saved in it resumes in the next one: 2 pursuers, 0.8-1.4 m/s, 0-9 obstacles and the
1.4 m radius that ``python -m psto_mj.evaluate`` uses. The stage's success history restarts empty;
everything else (weights, optimiser, iteration, seed schedule) continues as with ``--resume``.
Its iteration 175 (from ``checkpoints/default/model_150.pt``) is where the shipped policy's last
run starts (``checkpoints/value_noclip``, README "The shipped learned policy").
"""

from __future__ import annotations

import argparse
from pathlib import Path

from psto_mj.train import config_from_checkpoint, load_checkpoint, train

DROPPED_STAGE = 3


def main() -> None:
    fmt = argparse.RawDescriptionHelpFormatter
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=fmt)
    parser.add_argument("--resume", required=True, help="checkpoint of a default-curriculum run")
    parser.add_argument("--out", required=True, type=Path, help="run directory to write")
    parser.add_argument("--iterations", type=int, default=None, help="total iterations (default: the run's)")
    parser.add_argument("--quiet", action="store_true")
    args = parser.parse_args()

    resume, path = load_checkpoint(args.resume)
    saved = resume["train_config"]
    stages = list(saved["stages"])
    if len(stages) <= DROPPED_STAGE or stages[DROPPED_STAGE]["capture_radius"] != 1.6:
        parser.error(f"{path}: not a default-curriculum run (stage {DROPPED_STAGE} is not the 1.6 m one)")
    stage = resume["curriculum"]["stage"]
    if stage != DROPPED_STAGE:
        parser.error(f"{path} is in curriculum stage {stage}, expected {DROPPED_STAGE}")
    del stages[DROPPED_STAGE]
    cfg = config_from_checkpoint(saved, stages=tuple(stages), iterations=args.iterations)
    resume["curriculum"] = {**resume["curriculum"], "recent": [], "episodes_in_stage": 0}
    train(cfg, args.out, resume, quiet=args.quiet)


if __name__ == "__main__":
    main()
