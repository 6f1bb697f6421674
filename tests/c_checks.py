"""What every test of the C firmware (tests/test_c_*.py) shares: the skip/fail rule, the built
core as a fixture, and the random int32 inputs."""

from __future__ import annotations

import os
import random
from collections.abc import Callable

import pytest

from firmware import fixmath as fm
from hil_sim import cfirmware

I32_MIN = fm.INT32_MIN
I32_MAX = fm.INT32_MAX
PI = fm.PI_Q24


def unavailable(reason: str) -> None:
    """Skip with the reason; under CI=true the C core is required: fail."""
    if os.environ.get("CI") == "true":
        pytest.fail(f"C firmware required under CI: {reason}")
    pytest.skip(reason)


@pytest.fixture(scope="module")
def core():
    """(lib, ffi) of the C firmware."""
    try:
        return cfirmware.load()
    except cfirmware.CBuildError as exc:
        unavailable(str(exc))


def q24(value: float) -> int:
    """A value in Q24."""
    return round(value * fm.Q24_ONE)


def any_i32(r: random.Random) -> int:
    """An int32 of any magnitude: half uniform over int32, half log-uniform in magnitude."""
    value = r.randint(I32_MIN, I32_MAX)
    return value if r.random() < 0.5 else value >> r.randint(0, 31)


def angle(r: random.Random) -> int:
    """A bending-plane angle in (-pi, pi], a fifth of them within 4 LSB of +-pi or 0."""
    u = r.random()
    if u < 0.1:
        return r.choice((PI, -PI + 1)) - r.randint(0, 4) * (1 if r.random() < 0.5 else -1)
    if u < 0.2:
        return r.randint(-4, 4)
    return r.randint(-PI + 1, PI)


def i32_tuple(n: int) -> Callable[[random.Random], tuple]:
    """Inputs of ``n`` int32 of any magnitude."""
    return lambda r: tuple(any_i32(r) for _ in range(n))
