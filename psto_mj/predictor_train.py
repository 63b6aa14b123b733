"""Train the LSTM evader predictor on simulated evader trajectories and report its accuracy.

    python -m psto_mj.predictor_train --out psto_mj/data/evader_lstm.npz
        [--episodes N] [--seed S] [--epochs E]   (defaults: 400 episodes, seed 0, 300 epochs)

Steps (deterministic for a given ``--seed``):

1. Data (:mod:`psto_mj.training.predictor_data`): episodes of the real pursuit task with
   heuristic or random-walking teams, evader speeds uniform in 0.8-2.0 m/s, 2-4 pursuers, 0-9
   obstacles; the evader's true xy is recorded at the policy rate (10 Hz).
2. Training (:mod:`psto_mj.training.predictor_fit`): windows of these tracks, rotated and
   mirrored; half of the batches follow the effective-position process of eq. 4 under occlusion.
3. Evaluation (:mod:`psto_mj.training.predictor_report`): held-out episodes (other seeds) at 0.8,
   1.0, 1.2, 1.4, 1.6 and 2.0 m/s; ADE and FDE of the LSTM (numpy inference of the saved
   weights, as deployed) against constant-velocity extrapolation; a markdown report is printed
   and saved next to the weights.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import torch

from psto_mj.perception.predictor import LSTMPredictor
from psto_mj.tasks.config import TaskConfig
from psto_mj.training.predictor_data import (
    EVAL_SEED_OFFSET,
    EVAL_SPEEDS,
    TEAMS,
    MixedTeam,
    Track,
    episode_spec,
    held_out_episodes,
    simulate_track,
    simulate_tracks,
    training_seeds,
)
from psto_mj.training.predictor_fit import (
    DISP_SCALE,
    EvaderLSTM,
    FitConfig,
    WindowSampler,
    closed_loop,
    fit,
    future_targets,
    masked_distance,
    occlusion_masks,
)
from psto_mj.training.predictor_report import (
    eval_occlusion,
    evaluate,
    evaluate_track,
    report_markdown,
    step_cost_us,
)

TrainConfig = FitConfig
"""The fitting hyper-parameters under their former name."""
train = fit
"""The fitting under its former name."""

__all__ = [
    "DISP_SCALE",
    "EVAL_SEED_OFFSET",
    "EVAL_SPEEDS",
    "TEAMS",
    "EvaderLSTM",
    "FitConfig",
    "MixedTeam",
    "TrainConfig",
    "Track",
    "WindowSampler",
    "closed_loop",
    "episode_spec",
    "eval_occlusion",
    "evaluate",
    "evaluate_track",
    "fit",
    "future_targets",
    "main",
    "masked_distance",
    "occlusion_masks",
    "report_markdown",
    "simulate_track",
    "simulate_tracks",
    "step_cost_us",
    "train",
]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m psto_mj.predictor_train",
        description="Simulate evader trajectories, train the LSTM evader predictor, write its weights "
        "and an accuracy report (<out stem>_report.md) next to them.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    parser.add_argument("--out", type=Path, default=Path("psto_mj/data/evader_lstm.npz"), help="weight file")
    parser.add_argument("--episodes", type=int, default=400, help="training episodes")
    parser.add_argument("--eval-episodes", type=int, default=8, help="held-out episodes per evaluated speed")
    parser.add_argument("--seed", type=int, default=0, help="seeds data, augmentation and initialisation")
    parser.add_argument("--epochs", type=int, default=FitConfig.epochs, help="passes over the training steps")
    parser.add_argument("--hidden", type=int, default=FitConfig.hidden, help="LSTM hidden size")
    parser.add_argument(
        "--horizon", type=int, default=None, help="waypoints (default: TaskConfig's PSTO horizon)"
    )
    parser.add_argument("--threads", type=int, default=1, help="torch threads (1 keeps runs reproducible)")
    args = parser.parse_args(argv)

    torch.set_num_threads(args.threads)
    task = TaskConfig()
    horizon = args.horizon or task.psto.horizon
    dt, radius = task.control_dt, task.arena.radius
    cfg = FitConfig(epochs=args.epochs, hidden=args.hidden)
    t0 = time.perf_counter()

    train_seeds = training_seeds(args.seed, args.episodes)
    tracks = simulate_tracks(train_seeds, [None] * len(train_seeds), "train episodes")
    held_out = simulate_tracks(*held_out_episodes(args.seed, args.eval_episodes), "held-out episodes")
    t_sim = time.perf_counter() - t0
    steps = sum(len(t.xy) for t in tracks)
    print(
        f"simulated {len(tracks)} training tracks ({steps} steps) and {len(held_out)} held-out "
        f"in {t_sim:.0f} s"
    )

    model, history = fit(tracks, cfg, horizon, radius, args.seed)
    t_train = time.perf_counter() - t0 - t_sim
    meta = {
        "dt": dt,
        "disp_scale": DISP_SCALE,
        "arena_radius": radius,
        "seed": args.seed,
        "episodes": args.episodes,
        "epochs": args.epochs,
        "train_steps": steps,
        "final_loss_m": history[-1],
    }
    model.save_npz(args.out, meta)

    predictor = LSTMPredictor(horizon, dt, args.out)
    table = evaluate(held_out, predictor, dt, args.seed)
    cost = step_cost_us(predictor)
    header = [
        "# Evader LSTM predictor: accuracy on held-out simulated episodes",
        "",
        f"Command: `python -m psto_mj.predictor_train --out {args.out} --episodes {args.episodes} "
        f"--seed {args.seed} --epochs {args.epochs}`  ",
        f"Training: {len(tracks)} episodes, {steps} steps at 10 Hz, speeds 0.8-2.0 m/s, 2-4 pursuers "
        f"(janosov / apf / angelani / random walk), 0-9 obstacles; LSTM hidden {cfg.hidden}, "
        f"{args.epochs} epochs, final training loss {history[-1]:.4f} m.  ",
        f"Held-out: {args.eval_episodes} episodes per speed (seeds disjoint from training).  ",
        f"Time: simulation {t_sim:.0f} s, training {t_train:.0f} s.  ",
        f"Inference: {cost:.1f} us per step for 4 agents (numpy, median).  ",
        "CV last-2: velocity from the last two positions; CV true-vel: the simulator's true velocity.",
    ]
    text = report_markdown(table, header)
    report = args.out.with_name(args.out.stem + "_report.md")
    report.write_text(text)
    print(text)
    print(f"wrote {args.out} ({args.out.stat().st_size} bytes) and {report}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
