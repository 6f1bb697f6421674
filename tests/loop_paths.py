"""The closed loop's two paths for the suite's long runs.

The reference path is the Python firmware on the numpy plant (``LoopConfig``'s default). The
fast path is the C firmware (bit for bit the Python's: tests/test_c_node.py, the same arm-bus
logs through whole runs), the C plant kernel (within 1e-9 m of numpy's open loop:
tests/test_plant_kernel.py) and, on an ideal HIL channel, the direct HIL link (the bus's
frames and counters: tests/test_hil_link.py). The bars of the long scenario runs hold on both;
the suite runs most of them on the fast path and one of each kind on the reference path.
"""

from __future__ import annotations

import functools
import os

import pytest

from hil_sim import cfirmware

REFERENCE: dict[str, str] = {"firmware": "python", "plant_kernel": "numpy"}


@functools.cache
def _c_builds() -> str | None:
    try:
        cfirmware.load()
    except cfirmware.CBuildError as exc:
        return str(exc)
    return None


def fast() -> dict[str, str]:
    """LoopConfig fields of the fast path; where the C cannot be built here, the reference
    path (under CI=true, where the C is required, the test fails naming why)."""
    reason = _c_builds()
    if reason is not None:
        if os.environ.get("CI") == "true":
            pytest.fail(f"C firmware required under CI: {reason}")
        return dict(REFERENCE)
    return {"firmware": "c", "plant_kernel": "c"}
