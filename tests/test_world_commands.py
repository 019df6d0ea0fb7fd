"""check_command: what every world refuses before it follows a command, naming the field."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from goc_framework.api import Command, GocError, check_command

M = 2


def command(h: int = 3) -> Command:
    return Command(0.05, np.zeros((h, M, 4)), np.zeros((h, M, 4)), np.zeros(M, dtype=bool))


def test_a_well_formed_command_passes() -> None:
    check_command(command(), M)
    check_command(command(h=1), M)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"positions": np.zeros((3, M + 1, 4))}, r"command\.positions must have shape \(H, 2, 4\)"),
        ({"positions": np.zeros((0, M, 4))}, r"command\.positions .* H >= 1, got \(0, 2, 4\)"),
        ({"positions": np.zeros((M, 4))}, r"command\.positions .* got \(2, 4\)"),
        ({"velocities": np.zeros((3, M, 3))}, r"command\.velocities must have shape"),
        ({"velocities": np.full((3, M, 4), np.nan)}, r"command\.velocities has non-finite"),
        ({"positions": np.full((3, M, 4), np.inf)}, r"command\.positions has non-finite"),
        ({"gripper_close": np.zeros(M + 1, dtype=bool)}, r"gripper_close must have shape \(2,\)"),
        ({"dt": 0.0}, r"command\.dt must be a finite number > 0"),
        ({"dt": float("nan")}, r"command\.dt must be a finite number > 0"),
    ],
)
def test_a_bad_field_is_named(change: dict, message: str) -> None:
    with pytest.raises(GocError, match=message):
        check_command(replace(command(), **change), M)
