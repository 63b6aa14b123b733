"""The README's main job: train briefly, evaluate, render: ``python -m psto_mj.demo``.

With the embedded defaults it takes a few minutes on a laptop CPU and writes into ``--out``
(default ``runs/demo``):

- ``train/``: a smoke-preset training run (checkpoint, config, ONNX policy, learning curve);
- ``eval/``: the shipped policy (or the smoke-trained one if none ships) against the Janosov
  heuristic on a small grid (results.csv, report.md, plots);
- ``janosov.mp4`` and ``psto.mp4``: one episode each, 2 pursuers, 3 obstacles, 1.2 m/s evader.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

DEMO = {
    "train": ["--preset", "smoke"],
    "evaluate": ["--speeds", "0.8,1.2", "--obstacles", "3", "--team-sizes", "2", "--episodes", "10"],
    "render": ["--pursuers", "2", "--obstacles", "3", "--evader-speed", "1.2", "--seed", "0"],
}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m psto_mj.demo",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--out", default="runs/demo", help="output directory (default: runs/demo)")
    parser.add_argument("--workers", type=int, default=2, help="processes for training and evaluation")
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    from psto_mj import evaluate, render, train
    from psto_mj.policies.learned import shipped_policy_path

    t0 = time.time()
    print("[demo] 1/3 training (smoke preset)", flush=True)
    train.main([*DEMO["train"], "--out", str(out / "train"), "--workers", str(args.workers)])
    policy = (
        str(shipped_policy_path()) if shipped_policy_path().is_file() else str(out / "train" / "policy.onnx")
    )

    print(f"[demo] 2/3 evaluating {policy} against janosov", flush=True)
    evaluate.main(
        [
            "--controller",
            f"{policy},janosov",
            "--compare",
            *DEMO["evaluate"],
            "--workers",
            str(args.workers),
            "--out",
            str(out / "eval"),
        ]
    )

    print("[demo] 3/3 rendering", flush=True)
    for name, controller in (("janosov", "janosov"), ("psto", policy)):
        render.main(
            ["--controller", controller, *DEMO["render"], "--out", str(out / f"{name}.mp4"), "--quiet"]
        )
    print(f"[demo] done in {time.time() - t0:.0f} s: see {out}/eval/report.md and {out}/*.mp4")
    return 0


if __name__ == "__main__":
    sys.exit(main())
