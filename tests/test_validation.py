"""The shared configuration checks: one message format, bools are not numbers, bounds as given."""

from __future__ import annotations

import math

import pytest

from psto_mj.validation import (
    ConfigError,
    check_bool,
    check_choice,
    check_int,
    check_interval,
    check_positive,
    check_real,
    check_vector,
)


@pytest.mark.parametrize(
    "call, message",
    [
        (lambda: check_int("C", "n", 0, 1), "C.n must be an integer >= 1, got 0"),
        (lambda: check_int("C", "n", True, 0, 4), r"C.n must be an integer in \[0, 4\], got True"),
        (lambda: check_real("C", "x", 3.0, 0.0, 2.5), r"C.x must be a number in \[0, 2.5\], got 3.0"),
        (lambda: check_real("C", "x", 0.0, 0.0, 1.0, lo_open=True), r"in \(0, 1\], got 0.0"),
        (lambda: check_real("C", "x", -1.0, 0.0), r"C.x must be a number in \[0, inf\), got -1.0"),
        (lambda: check_real("C", "x", math.nan), "C.x must be a finite number, got nan"),
        (lambda: check_positive("C", ("a", 1.0), ("b", 0)), "C.b must be a finite number > 0, got 0"),
        (lambda: check_bool("C", "flag", 1), "C.flag must be true or false, got 1"),
        (lambda: check_choice("C", "mode", "x", ("a", "b")), "C.mode must be 'a' or 'b', got 'x'"),
        (lambda: check_interval("C", "iv", (2, 1)), r"C.iv must be an interval \(low, high\) with 0 <= low"),
        (lambda: check_interval("C", "iv", (0.2, 1.5), 0.0, 1.0), r"low <= high <= 1, got \(0.2, 1.5\)"),
        (lambda: check_vector("C", "v", (1, 0, 1), 3, positive=True), r"C.v must be 3 positive numbers"),
        (lambda: check_vector("C", "v", (1, -1), 2, nonnegative=True), r"C.v must be 2 numbers >= 0"),
    ],
)
def test_each_check_names_owner_field_requirement_and_value(call, message):
    with pytest.raises(ConfigError, match=message):
        call()


def test_valid_values_pass_and_config_errors_are_value_errors():
    check_int("C", "n", 4, 1, 4)
    check_real("C", "x", 1.0, 0.0, 1.0, lo_open=True)
    check_positive("C", ("a", 1e-9))
    check_interval("C", "iv", (1, 1))
    check_vector("C", "v", (0.0, 0.0), 2, nonnegative=True)
    assert issubclass(ConfigError, ValueError)
