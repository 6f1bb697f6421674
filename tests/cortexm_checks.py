"""What the emulated Cortex-M tests share: whether the cross toolchain and the emulator are
here, and an M0+ image of some C beside the firmware's library."""

from __future__ import annotations

import os
import shutil
from pathlib import Path
from typing import TYPE_CHECKING

import pytest

from hil_sim.cortexm import toolchain

if TYPE_CHECKING:
    from hil_sim.cortexm.emulator import Emulator


def missing() -> str | None:
    """None if arm-none-eabi-gcc, its binutils and unicorn are here, else what is missing."""
    reason = toolchain.available() or (None if shutil.which("arm-none-eabi-size")
                                       else "no binutils")
    try:
        import unicorn  # noqa: F401
    except ImportError:
        reason = reason or "no unicorn (pip install unicorn)"
    return reason


def require() -> None:
    """Skip with the reason where the toolchain is missing; under CI=true fail instead."""
    reason = missing()
    if reason:
        if os.environ.get("CI") == "true":
            pytest.fail(f"the Cortex-M tests are required under CI: {reason}", pytrace=False)
        pytest.skip(reason)


def m0plus_image(tmp_path_factory: pytest.TempPathFactory, name: str, source: str,
                 keep: tuple[str, ...]) -> Emulator:
    """An Emulator of ``source`` (C text) linked with the firmware for the M0+, the
    functions ``keep`` kept (the toolchain required first)."""
    require()
    from hil_sim.cortexm.emulator import Emulator
    path: Path = tmp_path_factory.mktemp(name) / f"{name}.c"
    path.write_text(source)
    return Emulator(toolchain.link("m0plus", path, keep), "m0plus")
