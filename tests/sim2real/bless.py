"""Goldens of the log-replay regression suite: check them, or re-bless them on purpose.

    python tests/sim2real/bless.py            # replay every case, say what changed, rewrite the goldens
    python tests/sim2real/bless.py --check    # only compare (exit 1 if anything changed)
    python tests/sim2real/bless.py --logs     # first regenerate the logs (see tests/sim2real/scenes.py)

A golden ``data/<case>.golden.npz`` holds what ``python -m psto_mj.sim2real.replay`` produced for the
case's log and flags (:data:`CASES`) with the fixed policy ``data/policy_seed0.onnx`` and the ``cv``
evader predictor: ``t``, ``psto``, ``proprio``, ``action``, ``valid``, ``evader_observed``. Re-bless
after a deliberate change to the encoder, the filters, the alignment or the policy path, and say why
in the commit.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import sys
import tempfile
import warnings
from pathlib import Path

import numpy as np

DATA = Path(__file__).with_name("data")
KEYS = ("t", "psto", "proprio", "action", "valid", "evader_observed")
ATOL = {"t": 1e-9, "psto": 1e-5, "proprio": 1e-6, "action": 1e-5}
"""Float tolerances: the encoder's float32 output and the policy's ONNX Runtime arithmetic."""

TEAM = ["--pursuers", "0,1", "--evader", "2"]
MOVING = [*TEAM, "--arena-center", "1,-0.5"]
UAVS = ["uav0", "uav1", "uav2"]
CASES: dict[str, tuple[str | list[str], list[str]]] = {  # name -> (log(s) in data/, replay flags)
    "sim_episode": ("sim_episode", [*TEAM, "--fusion", "ideal", "--no-boundary"]),
    "sim_episode_wall": ("sim_episode", [*TEAM, "--fusion", "ideal"]),
    "static": ("static", [*TEAM, "--no-boundary"]),
    "delays": ("delays", [*TEAM, "--arena-center", "1,-0.5"]),
    "drops": ("drops", [*TEAM, "--arena-center", "1,-0.5"]),
    "missing_teammate": (
        "missing_teammate",
        ["--pursuers", "0,1,3", "--evader", "2", "--arena-center", "1,-0.5"],
    ),
    # The `delays` flight in other topic profiles (scenes.write_profile_logs): per-drone bags with
    # /tf_static; FAST-LIO body-frame twist with a sqlite3 bag; MARSIM names without an evader; a YAML
    # profile with a motion-capture evader. All but marsim give the `delays` numbers back.
    "swarm_lio2": (
        [f"swarm_lio2/{u}" for u in UAVS], [*MOVING, "--topics", "swarm-lio2", "--extrinsics-from-tf"]
    ),
    "fast_lio": (
        [f"fast_lio/{u}" for u in UAVS], [*MOVING, "--topics", "fast-lio", "--lidar-offset", "0,0,0.09"]
    ),
    "marsim": (["marsim/flight"], ["--pursuers", "0,1", "--arena-center", "1,-0.5", "--topics", "marsim",
                                   "--lidar-offset", "0,0,0.09"]),
    "mocap_yaml": ([], [*MOVING, "--topics", str(DATA / "mocap_yaml" / "profile.yaml")]),
}  # fmt: skip
"""Every case pins the ``cv`` predictor (below): retraining the shipped LSTM must not break the goldens,
as a new shipped policy must not (hence the fixed policy). The LSTM path is tested without a golden."""
FIXED = ["--predictor", "cv", "--policy", str(DATA / "policy_seed0.onnx")]


def golden_path(case: str) -> Path:
    return DATA / f"{case}.golden.npz"


def replay_case(case: str, out: Path, log: Path | None = None, extra: list[str] = ()) -> tuple[int, str]:
    """Run the replay CLI in-process for ``case`` (optionally on another copy of its log); (exit code,
    stderr)."""
    from psto_mj.sim2real.replay import main

    folder, flags = CASES[case]
    logs = [log] if log is not None else [DATA / f for f in ([folder] if isinstance(folder, str) else folder)]
    argv = [*map(str, logs), *flags, *FIXED]
    argv += ["--out", str(out), "--quiet", *extra]
    err = io.StringIO()
    with (
        contextlib.redirect_stderr(err),
        contextlib.redirect_stdout(io.StringIO()),
        warnings.catch_warnings(),
    ):
        warnings.simplefilter("always")
        code = main(argv)
    return code, err.getvalue()


def load(path: Path) -> dict[str, np.ndarray]:
    with np.load(path) as z:
        return {k: z[k] for k in KEYS}


def differences(new: dict[str, np.ndarray], old: dict[str, np.ndarray]) -> list[str]:
    """What differs beyond tolerance, one line per array; empty when the replay matches."""
    out = []
    for k in KEYS:
        a, b = new[k], old[k]
        if a.shape != b.shape:
            out.append(f"{k}: shape {b.shape} -> {a.shape}")
            continue
        if a.dtype == bool:
            if (bad := np.argwhere(a != b)).size:
                out.append(f"{k}: {len(bad)} entries flipped, first at (frame, pursuer) {tuple(bad[0])}")
            continue
        both_nan = np.isnan(a) & np.isnan(b)
        d = np.where(both_nan, 0.0, np.abs(a.astype(np.float64) - b))
        d = np.where(np.isnan(d), np.inf, d)  # NaN on one side only
        if (bad := np.argwhere(d > ATOL.get(k, 1e-6))).size:
            frames = np.unique(bad[:, 0])
            out.append(
                f"{k}: max |diff| {d.max():.3g} in {len(bad)} entries of {len(frames)} frames "
                f"({frames[0]}..{frames[-1]})"
            )
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--check", action="store_true", help="compare only, write nothing")
    p.add_argument("--logs", action="store_true", help="regenerate the logs and the policy first")
    p.add_argument("cases", nargs="*", default=list(CASES), help="cases (default: all)")
    args = p.parse_args(argv)
    if args.logs and not args.check:
        import scenes

        scenes.write_all(DATA)
        print(f"regenerated the logs in {DATA}")
    changed = 0
    with tempfile.TemporaryDirectory() as tmp:
        for case in args.cases:
            out = Path(tmp) / f"{case}.npz"
            code, err = replay_case(case, out)
            if code != 0:
                print(f"{case}: replay failed (exit {code}): {err.strip()}")
                return 2
            new, gold = load(out), golden_path(case)
            lines = differences(new, load(gold)) if gold.exists() else ["no golden yet"]
            changed += bool(lines)
            print(f"{case}: " + ("unchanged" if not lines else "CHANGED\n  " + "\n  ".join(lines)))
            if lines and not args.check:
                np.savez_compressed(gold, **new)
                print(f"  wrote {gold.relative_to(DATA.parent.parent.parent)}")
    if args.check:
        return 1 if changed else 0
    print(f"{changed} golden(s) re-blessed" if changed else "all goldens unchanged")
    return 0


if __name__ == "__main__":
    sys.exit(main())
