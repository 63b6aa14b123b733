"""The progressive training curriculum (paper Sec. III-C-4).

Stages raise the evader's speed and the obstacle count, shrink the capture radius from a large
start, and grow the team 2 -> 3 -> 4. A stage advances when the success rate over its last
``window`` finished episodes reaches ``advance_at`` (and at least ``min_episodes`` ran in it).
With ``replay`` > 0, that share of episodes is drawn from the earlier stages of the same team
size instead (:class:`StageMix`), so that what was learned there keeps being practised; only
the current stage's episodes count towards advancing. The state (stage index and recent
outcomes) goes into every checkpoint, so a resumed run continues where it was.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np

from psto_mj.tasks.config import EVADER_SPEED_RANGE, MAX_OBSTACLES, MAX_PURSUERS
from psto_mj.validation import check_int, check_interval, check_real

CAPTURE_RADIUS_RANGE = (0.3, 5.0)
"""m: from a tight catch to the first stages' large, easy radius."""


@dataclass(frozen=True)
class Stage:
    """Episode conditions of one curriculum stage; each episode samples within the ranges."""

    team_size: int
    speed: tuple[float, float]
    """Evader speed range, m/s."""
    obstacles: tuple[int, int]
    """Obstacle count range (inclusive)."""
    capture_radius: float
    """m."""

    def __post_init__(self) -> None:
        check_int("Stage", "team_size", self.team_size, 1, MAX_PURSUERS)
        check_interval("Stage", "speed", self.speed, *EVADER_SPEED_RANGE)
        check_interval("Stage", "obstacles", self.obstacles, 0, MAX_OBSTACLES)
        check_real("Stage", "capture_radius", self.capture_radius, *CAPTURE_RADIUS_RANGE)

    def sample(self, rng: np.random.Generator) -> dict[str, float | int]:
        """Conditions for one episode (``configure_episodes`` keyword arguments)."""
        return {
            "evader_speed": float(rng.uniform(*self.speed)),
            "num_obstacles": int(rng.integers(self.obstacles[0], self.obstacles[1] + 1)),
            "capture_radius": self.capture_radius,
        }


@dataclass(frozen=True)
class StageMix:
    """Where a world draws its next episode from: ``current``, or with probability ``replay``
    one of ``earlier`` (uniformly). Sent to the simulation workers in place of a bare stage."""

    current: Stage
    earlier: tuple[Stage, ...] = ()
    replay: float = 0.0

    @property
    def team_size(self) -> int:
        return self.current.team_size

    def sample(self, rng: np.random.Generator) -> tuple[dict[str, float | int], bool]:
        """Conditions for one episode, and whether they come from an earlier stage."""
        # No extra draw without replay: runs without it keep their episodes bit for bit.
        if self.replay > 0.0 and self.earlier and rng.random() < self.replay:
            return self.earlier[int(rng.integers(len(self.earlier)))].sample(rng), True
        return self.current.sample(rng), False


DEFAULT_STAGES: tuple[Stage, ...] = (
    Stage(2, (0.4, 0.8), (0, 3), 2.4),
    Stage(2, (0.6, 1.0), (0, 6), 2.0),
    Stage(2, (0.7, 1.1), (0, 9), 1.8),
    Stage(2, (0.8, 1.2), (0, 9), 1.6),
    Stage(2, (0.8, 1.4), (0, 9), 1.4),
    Stage(2, (0.8, 1.6), (0, 9), 1.4),
    Stage(2, (0.8, 2.0), (0, 9), 1.4),
    Stage(3, (0.8, 2.0), (0, 9), 1.4),
    Stage(4, (0.8, 2.0), (0, 9), 1.4),
)


@dataclass
class Curriculum:
    """Stage bookkeeping.

    Args:
        stages: the stages in order.
        advance_at: success rate that advances a stage.
        window: finished episodes the success rate is measured over.
        min_episodes: episodes a stage runs at least.
        replay: share of episodes drawn from earlier stages of the current team size.
    """

    stages: tuple[Stage, ...] = DEFAULT_STAGES
    advance_at: float = 0.8
    window: int = 200
    min_episodes: int = 200
    replay: float = 0.0
    stage: int = 0
    episodes_in_stage: int = 0
    recent: deque = field(default_factory=deque)

    def __post_init__(self) -> None:
        if not self.stages:
            raise ValueError("a curriculum needs at least one stage")
        check_real("Curriculum", "advance_at", self.advance_at, 0.0, 1.0, lo_open=True)
        check_int("Curriculum", "window", self.window, lo=1)
        check_int("Curriculum", "min_episodes", self.min_episodes, lo=0)
        check_real("Curriculum", "replay", self.replay, 0.0, 1.0, hi_open=True)
        self.recent = deque(self.recent, maxlen=self.window)

    @property
    def current(self) -> Stage:
        return self.stages[self.stage]

    def mix(self) -> StageMix:
        """The current stage with the earlier stages of its team size, for the workers."""
        team = self.current.team_size
        earlier = tuple(s for s in self.stages[: self.stage] if s.team_size == team)
        return StageMix(self.current, earlier, self.replay)

    @property
    def team_sizes(self) -> list[int]:
        return sorted({s.team_size for s in self.stages})

    @property
    def success_rate(self) -> float:
        return float(np.mean(self.recent)) if self.recent else 0.0

    def record(self, successes: list[bool]) -> bool:
        """Add finished episodes of the current stage; returns True when the stage advanced."""
        for s in successes:
            self.recent.append(bool(s))
        self.episodes_in_stage += len(successes)
        last = self.stage == len(self.stages) - 1
        ready = len(self.recent) >= self.window and self.episodes_in_stage >= self.min_episodes
        if not last and ready and self.success_rate >= self.advance_at:
            self.stage += 1
            self.episodes_in_stage = 0
            self.recent.clear()
            return True
        return False

    def state_dict(self) -> dict:
        return {"stage": self.stage, "episodes_in_stage": self.episodes_in_stage, "recent": list(self.recent)}

    def load_state_dict(self, state: dict) -> None:
        stage = int(state["stage"])
        if not 0 <= stage < len(self.stages):
            raise ValueError(
                f"checkpoint curriculum stage {stage} does not exist in this curriculum "
                f"({len(self.stages)} stages)"
            )
        self.stage = stage
        self.episodes_in_stage = int(state.get("episodes_in_stage", 0))
        self.recent = deque((bool(x) for x in state.get("recent", [])), maxlen=self.window)
