"""Policy inference latency at batch 1: torch and ONNX Runtime, one thread each.

``python benchmarks/bench_policy.py [--policy PATH] [--repeats 2000]``

Uses the shipped policy when present (else an untrained actor of the same architecture; the
cost does not depend on the weights). The paper reports 1.26 ms on an i7-1360P; the target
here is <= 0.5 ms. Also times the whole onboard step for one pursuer: PSTO encoding of a
20,000-point cloud plus inference, and the reflection average the shipped ``psto`` flies
(``LearnedPolicy.symmetric``): the network and its reflection in one batch of two rows, averaged,
and the same average exported as one ONNX graph (``export_onnx(..., symmetric=True)``, the
shipped ``.onnx``). The plain rows time the network alone (``psto+plain``).
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
import warnings

import numpy as np
import torch

from psto_mj.perception.psto import encode
from psto_mj.policies.learned import LearnedPolicy, shipped_policy_path


def median_ms(fn, repeats: int) -> tuple[float, float]:
    for _ in range(50):
        fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    times.sort()
    return statistics.median(times) * 1e3, times[int(0.9 * len(times))] * 1e3


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--policy", default=None)
    parser.add_argument("--repeats", type=int, default=2000)
    parser.add_argument("--cpu", type=int, default=0)
    args = parser.parse_args()
    os.sched_setaffinity(0, {args.cpu})
    torch.set_num_threads(1)
    path = args.policy or (shipped_policy_path() if shipped_policy_path().is_file() else None)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        policy = LearnedPolicy(path, symmetric=False) if path else LearnedPolicy.untrained(0)
        onnx_path = policy.export_onnx("/tmp/psto_bench_policy.onnx")
        sym_graph = LearnedPolicy(policy.export_onnx("/tmp/psto_bench_policy_sym.onnx", symmetric=True))
        sym_torch = LearnedPolicy(path) if path else LearnedPolicy.untrained(0)
    sym_torch.symmetric = True  # the shipped file says so already; an untrained actor does not
    onnx, sym_onnx = LearnedPolicy(onnx_path), LearnedPolicy(onnx_path, symmetric=True)
    rng = np.random.default_rng(0)
    psto = rng.uniform(0, 10, (1, 2, 6, 120)).astype(np.float32)
    proprio = rng.normal(size=(1, 12)).astype(np.float32)
    cloud = rng.normal(size=(20_000, 3)).astype(np.float32) * 5
    rows = [
        ("torch (psto+plain)", median_ms(lambda: policy.act_arrays(psto, proprio), args.repeats)),
        ("ONNX Runtime", median_ms(lambda: onnx.act_arrays(psto, proprio), args.repeats)),
        (
            "torch, + reflection (psto)",
            median_ms(lambda: sym_torch.act_arrays(psto, proprio), args.repeats),
        ),
        (
            "ONNX Runtime, + reflection",
            median_ms(lambda: sym_onnx.act_arrays(psto, proprio), args.repeats),
        ),
        (
            "ONNX Runtime, the reflection in the graph (--sym export)",
            median_ms(lambda: sym_graph.act_arrays(psto, proprio), args.repeats),
        ),
        (
            "encode 20k points + ONNX",
            median_ms(lambda: onnx.act_arrays(encode(cloud, None, None)[None], proprio), args.repeats // 4),
        ),
    ]
    print(f"policy: {path or 'untrained actor (same architecture)'}; batch 1, one thread")
    print("| backend | median (ms) | p90 (ms) | target |")
    print("|---|---|---|---|")
    for name, (med, p90) in rows:
        print(
            f"| {name} | {med:.3f} | {p90:.3f} | {'<= 0.5' if 'encode' not in name else '(onboard step)'} |"
        )


if __name__ == "__main__":
    main()
