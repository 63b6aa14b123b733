"""Evaluation metrics on synthetic episode lists, against values computed by hand."""

from __future__ import annotations

import math
from dataclasses import dataclass

import pytest

from psto_mj.evaluation.metrics import aggregate, wilson_interval
from psto_mj.evaluation.paper import TABLE_I, ct_matches, paper_column, paper_value


@dataclass
class Ep:
    outcome: str
    steps: int


# Hand values: p = k/n, z = 1.96, centre = (p + z^2/2n) / (1 + z^2/n),
# half = z sqrt(p(1-p)/n + z^2/4n^2) / (1 + z^2/n). 0/10: hi = z^2 / (n + z^2) = 3.8415 / 13.8415.
@pytest.mark.parametrize(
    "k, n, lo, hi",
    [
        (0, 10, 0.0, 0.27753),
        (10, 10, 0.72247, 1.0),
        (7, 10, 0.39678, 0.89221),
        (140, 150, 0.88164, 0.96339),
        (75, 150, 0.42099, 0.57901),
    ],
)
def test_wilson_interval_hand_values(k: int, n: int, lo: float, hi: float) -> None:
    got = wilson_interval(k, n)
    assert got == pytest.approx((lo, hi), abs=5e-5)


def test_wilson_interval_edges() -> None:
    assert wilson_interval(0, 150)[0] == 0.0 and wilson_interval(150, 150)[1] == 1.0
    assert all(math.isnan(x) for x in wilson_interval(0, 0))
    with pytest.raises(ValueError, match="successes"):
        wilson_interval(11, 10)
    lo, hi = wilson_interval(5, 10)  # symmetric around 1/2
    assert lo == pytest.approx(1 - hi)


def test_aggregate_counts_and_capture_time_over_successes_only() -> None:
    eps = [Ep("capture", 100), Ep("capture", 120), Ep("capture", 140), Ep("timeout", 300)]
    eps += [Ep("collision", 40), Ep("escape", 75), Ep("timeout", 300), Ep("error", 3)]
    m = aggregate(eps)
    assert (m.episodes, m.captures) == (8, 3)
    assert m.success_rate == pytest.approx(3 / 8)
    assert (m.sr_ci_low, m.sr_ci_high) == pytest.approx(wilson_interval(3, 8))
    assert m.capture_time_mean == pytest.approx(120.0)  # not dragged by the 300-step timeouts
    assert m.capture_time_std == pytest.approx(20.0)  # sample std of 100, 120, 140
    assert (m.collisions, m.escapes, m.timeouts, m.errors) == (1, 1, 2, 1)


def test_aggregate_without_or_with_one_capture() -> None:
    none = aggregate([Ep("timeout", 300), Ep("collision", 12)])
    assert none.success_rate == 0.0 and none.sr_ci_low == 0.0
    assert math.isnan(none.capture_time_mean) and math.isnan(none.capture_time_std)
    one = aggregate([Ep("capture", 90), Ep("timeout", 300)])
    assert one.capture_time_mean == 90.0 and math.isnan(one.capture_time_std)
    empty = aggregate([])
    assert empty.episodes == 0 and math.isnan(empty.success_rate)


def test_paper_results_transcription() -> None:
    # A cell of each method, 2-vs-1 with 3 obstacles.
    assert paper_value("Angelani", 0.8, 3, 2) == (97.22, 119.05)
    assert paper_value("APF", 1.2, 3, 2) == (36.81, 144.38)
    assert paper_value("Janosov", 1.6, 3, 2) == (15.28, 211.68)
    assert paper_value("PSTO", 1.2, 3, 2) == (98.61, 125.70)
    assert paper_value("APF", 1.0, 0, 2) == (0.0, None)  # printed as "-"
    assert paper_value("PSTO", 2.0, 6, 4) == (89.84, 102.97)  # Table II
    assert paper_value("APF", 0.8, 3, 3) is None and paper_value("APF", 2.0, 3, 2) is None
    assert all(len(rows) == 5 and all(len(r) == 4 for r in rows.values()) for rows in TABLE_I.values())
    assert paper_column("APF") == "APF" and paper_column("hover") is None
    assert paper_column("my_policy", learned=True) == "PSTO"
    assert paper_column("reactive", learned=True) == "Purely Reactive"
    assert paper_column("my_run", learned=True, kind="velocity") == "Velocity-Aware"
    assert paper_column("velocity", learned=True, kind="velocity") == "Velocity-Aware"


def test_a_capture_time_matches_the_papers_within_15_percent_either_side() -> None:
    assert ct_matches(115.0, 100.0) and ct_matches(85.0, 100.0) and ct_matches(100.0, 100.0)
    assert not ct_matches(115.2, 100.0) and not ct_matches(84.8, 100.0)
    assert not ct_matches(float("nan"), 100.0)  # no capture, no capture time
    assert not ct_matches(100.0, None)  # the paper prints "-"
