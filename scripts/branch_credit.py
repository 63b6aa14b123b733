"""Step-level credit by branching: label a student's states with the turn that caught sooner.

    python scripts/branch_credit.py collect runs/branch --cells 2:6:120,2:3:40,2:0:30 \
        --others 20 --seed 13 --workers 2 [--verify]
    python scripts/branch_credit.py fit runs/branch/rows.npz runs/branch/policy.pt

``collect`` flies each episode once with the student (at the speed limit, with its own task
overrides and the braking evader), then at a few random steps replays it exactly to that step
(:class:`psto_mj.evaluation.sensitivity.Turned`) and flies ``--turns`` held turns of the
commands (N(0, ``--spread``) rad a pursuer, ``--hold`` steps) before the student flies on. Where
the best turn catches at least ``--margin`` steps sooner than the student's own continuation
(with ``--verify``, also in a replicate: both flights turned by another 0.02 rad), the window's
states are kept with the turned commands as labels. Every state of the student's own flights is
kept too, labelled with its own command (``kind`` 0), as the anchor of the fit.

``fit`` fine-tunes the student's direction (cosine loss) on batches with a ``--share`` of
improved rows and the rest anchor rows, and writes the policy file.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from psto_mj.evaluation.grid import Condition, episode_seed
from psto_mj.evaluation.parallel import map_jobs
from psto_mj.evaluation.sensitivity import Turned, world

SPEED = 2.0
EPSILON = 0.02


class Recorder(Turned):
    """A :class:`Turned` flight that keeps the observations of the turn's window (or of every step)."""

    def __init__(self, *args, every: bool = False, **kwargs):
        super().__init__(*args, **kwargs)
        self.every, self.rows = every, []

    def act(self, obs):
        t, t0 = len(self.commands), len(self.prefix)
        command = super().act(obs)
        if self.every or t0 <= t < t0 + self.hold:
            self.rows.append(
                (np.asarray(obs["psto"], np.float16), np.asarray(obs["proprio"], np.float32), command)
            )
        return command


def _episode(job: tuple) -> tuple:
    from psto_mj.policies.rollout import run_episode

    student, cond, ep, a = job
    ctrl, env = world(student + "+full", cond, {"evader": {"brake": True}})
    seed = episode_seed(cond, ep, a["seed"])
    limit = env.task.config.episode_steps

    def fly(turned: Turned) -> int:
        r = run_episode(env, turned, seed=seed)
        return r.steps if r.outcome == "capture" else limit + 100  # a miss scores worse than any catch

    own = Recorder(ctrl, every=True)
    base = fly(own)
    rng = np.random.default_rng([seed, 7])
    starts = np.arange(0, max(len(own.commands) - a["hold"], 1), 5)
    n = a["points"] if base <= limit else a["points_failed"]
    windows, branches = [], []
    for t0 in np.sort(rng.choice(starts, size=min(n, len(starts)), replace=False)):
        prefix = own.commands[:t0]
        tried = []
        for _ in range(a["turns"]):
            rec = Recorder(ctrl, prefix, rng.normal(0.0, a["spread"], cond.team_size), a["hold"])
            tried.append((fly(rec), rec))
        best, rec = min(tried, key=lambda x: x[0])
        ok = best <= base - a["margin"]
        if ok and a["verify"]:
            again = fly(Turned(ctrl, prefix, rng.normal(0.0, EPSILON, cond.team_size), a["hold"]))
            turn = rec.angles + rng.normal(0.0, EPSILON, cond.team_size)
            ok = fly(Turned(ctrl, prefix, turn, a["hold"])) <= again - a["margin"]
        branches.append((int(t0), base, int(best), bool(ok)))
        if ok:
            windows.append(rec.rows)
    return (cond.team_size, cond.obstacles), base, branches, own.rows, windows


def _stack(rows, kind: int, team: int) -> dict[str, np.ndarray]:
    psto, proprio, command = (np.stack(x) for x in zip(*rows, strict=True))
    n = command.shape[0] * command.shape[1]
    return {
        "psto": psto.reshape(n, *psto.shape[2:]),
        "proprio": proprio.reshape(n, -1),
        "action": command.reshape(n, 2).astype(np.float32),
        "kind": np.full(n, kind, np.int8),
        "team": np.full(n, team, np.int8),
    }


def collect(args: argparse.Namespace) -> None:
    cells = {}
    for item in args.cells.split(","):
        team, obst, n = (int(x) for x in item.split(":"))
        cells[(team, obst)] = n
    if args.others:
        for team in (2, 3, 4):
            for obst in (0, 3, 6):
                cells.setdefault((team, obst), args.others)
    opts = {
        k: getattr(args, k)
        for k in ("seed", "turns", "spread", "hold", "margin", "points", "points_failed", "verify")
    }
    jobs = [
        (args.student, Condition(SPEED, o, t), ep, opts) for (t, o), n in cells.items() for ep in range(n)
    ]
    jobs.sort(key=lambda j: episode_seed(j[1], j[2], 99))  # cells interleaved: a stopped run has a spread
    args.out.mkdir(parents=True, exist_ok=True)
    parts, log, t0 = [], [], time.time()
    for i, (cell, base, branches, own, windows) in enumerate(
        map_jobs(_episode, jobs, args.workers, ordered=False)
    ):
        log.append({"cell": cell, "base": base, "branches": branches})
        parts.append(_stack(own, 0, cell[0]))
        parts += [_stack(w, 1, cell[0]) for w in windows]
        kept = sum(b[3] for e in log for b in e["branches"])
        print(f"{i + 1}/{len(jobs)} episodes, {time.time() - t0:.0f} s, {kept} windows kept", flush=True)
    np.savez(args.out / "rows.npz", **{k: np.concatenate([p[k] for p in parts]) for k in parts[0]})
    (args.out / "log.json").write_text(
        json.dumps({"options": opts, "student": args.student, "episodes": log})
    )


def fit(args: argparse.Namespace) -> None:
    import torch
    from tensordict import TensorDict

    from psto_mj.policies.learned import LearnedPolicy

    torch.manual_seed(0)
    pol = LearnedPolicy(args.student, full_speed=True)
    actor = pol.actor.train()
    d = np.load(args.rows)
    psto, proprio = torch.from_numpy(d["psto"]), torch.from_numpy(d["proprio"])
    target = torch.nn.functional.normalize(torch.from_numpy(d["action"]).float(), dim=1)
    rng = np.random.default_rng(0)
    imp, own = (
        rng.permutation(np.flatnonzero(d["kind"] == 1)),
        rng.permutation(np.flatnonzero(d["kind"] == 0)),
    )
    held = (imp[: len(imp) // 10], own[: len(own) // 20])
    imp, own = imp[len(imp) // 10 :], own[len(own) // 20 :]

    def loss_of(idx: np.ndarray) -> torch.Tensor:
        ix = torch.from_numpy(idx)
        actor(
            TensorDict({"psto": psto[ix].float(), "proprio": proprio[ix]}, batch_size=[len(ix)]),
            stochastic_output=True,
        )
        return (1 - torch.nn.functional.cosine_similarity(actor.output_mean, target[ix], dim=1)).mean()

    def held_out() -> str:
        with torch.no_grad():
            return ", ".join(
                f"{name} {loss_of(ix).item():.4f}" for name, ix in zip(("improved", "own"), held, strict=True)
            )

    print(f"{len(imp)} improved and {len(own)} own rows; held-out loss: {held_out()}")
    opt = torch.optim.Adam(actor.parameters(), lr=args.lr)
    n_imp = int(256 * args.share)
    for step in range(1, args.steps + 1):
        loss = loss_of(np.concatenate([rng.choice(imp, n_imp), rng.choice(own, 256 - n_imp)]))
        opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(actor.parameters(), 1.0)
        opt.step()
        if step % 500 == 0 or step == args.steps:
            print(f"step {step}: held-out loss {held_out()}", flush=True)
    actor.eval()
    print("wrote", pol.save(args.policy))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    sub = parser.add_subparsers(dest="command", required=True)
    c = sub.add_parser("collect", help="fly the student, branch, and keep the improved windows")
    c.add_argument("out", type=Path)
    c.add_argument("--student", default="checkpoints/student_la/model_1.pt")
    c.add_argument("--cells", default="2:6:120,2:3:40,2:0:30", help="TEAM:OBSTACLES:EPISODES,... at 2.0 m/s")
    c.add_argument("--others", type=int, default=20, help="episodes in each other Table II cell (0: none)")
    c.add_argument("--seed", type=int, default=13)
    c.add_argument("--turns", type=int, default=4)
    c.add_argument("--spread", type=float, default=0.4)
    c.add_argument("--hold", type=int, default=10)
    c.add_argument("--margin", type=int, default=10)
    c.add_argument("--points", type=int, default=5)
    c.add_argument("--points-failed", type=int, default=8)
    c.add_argument("--verify", action="store_true")
    c.add_argument("--workers", type=int, default=2)
    f = sub.add_parser("fit", help="fine-tune the student on the kept windows")
    f.add_argument("rows", type=Path)
    f.add_argument("policy", type=Path)
    f.add_argument("--student", default="checkpoints/student_la/model_1.pt")
    f.add_argument("--steps", type=int, default=1000)
    f.add_argument("--share", type=float, default=0.3)
    f.add_argument("--lr", type=float, default=1e-4)
    args = parser.parse_args(argv)
    (collect if args.command == "collect" else fit)(args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
