"""The rules of the C firmware (issue 15), checked on the sources and on what the compiler
makes of them: no float or double anywhere in firmware/c/, no header beyond <stdint.h>,
<stddef.h> and <string.h>, and no library call but memcpy and memset (every undefined symbol
of every object file is another firmware function, or one of those two: no malloc, no printf,
no libm, no soft-float helper); with the build options SOFTARM_GRAVITY_LAW and
SOFTARM_TOPOLOGY on (the gravity law's and the run-time topology change's code, which the
default cross builds leave out), each alone and both, every source compiles warning-free
with the strict set on the host and both Cortex-M targets."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest
from c_checks import compiler, unavailable

from hil_sim import cfirmware

FIRMWARE_C = sorted(cfirmware.C_DIR.glob("*.c"))
FIRMWARE_FILES = FIRMWARE_C + sorted(cfirmware.C_DIR.glob("*.h"))
ALLOWED_HEADERS = {"stdint.h", "stddef.h", "string.h"}
ALLOWED_LIBC = {"memcpy", "memset"}
_COMMENT = re.compile(r"/\*.*?\*/", re.DOTALL)


def code_of(path: Path) -> str:
    """The file without its comments."""
    return _COMMENT.sub("", path.read_text())


def test_no_float_or_double_in_the_firmware() -> None:
    found = [f"{p.name}: {word}" for p in FIRMWARE_FILES
             for word in re.findall(r"\b(float|double|long double)\b", code_of(p))]
    assert found == []


def test_only_the_allowed_system_headers() -> None:
    used = {name for p in FIRMWARE_FILES for name in re.findall(r"#include <([^>]+)>", code_of(p))}
    assert used <= ALLOWED_HEADERS, used - ALLOWED_HEADERS


def test_no_library_call_but_memcpy_and_memset(tmp_path: Path) -> None:
    defined: set[str] = set()
    undefined: dict[str, set[str]] = {}
    for source in FIRMWARE_C:
        obj = tmp_path / f"{source.stem}.o"
        subprocess.run([compiler(), "-std=c99", "-O2", "-c", str(source), "-o", str(obj)],
                       check=True)
        for line in subprocess.run(["nm", str(obj)], capture_output=True, text=True,
                                   check=True).stdout.splitlines():
            kind, name = line.split()[-2:]
            if kind == "U":
                undefined.setdefault(name, set()).add(source.name)
            elif kind in "TDBR":
                defined.add(name)
    foreign = {name: files for name, files in undefined.items()
               if name not in defined and name not in ALLOWED_LIBC}
    assert foreign == {}, foreign
    assert defined >= {"agent_step", "dyn_step", "node_kinematic_task", "rx_checker_receive"}


#: the host's strict warning set (tests/test_c_fixmath.py, hil_sim/cortexm/toolchain.py)
STRICT = ("-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-Wconversion", "-Wshadow")


#: the build options' sets checked (each option alone, and both)
OPTIONS = (("-DSOFTARM_GRAVITY_LAW=1",), ("-DSOFTARM_TOPOLOGY=1",),
           ("-DSOFTARM_GRAVITY_LAW=1", "-DSOFTARM_TOPOLOGY=1"))


@pytest.mark.parametrize("options", OPTIONS)
@pytest.mark.parametrize("target", ["host", "m0plus", "m4f"])
def test_the_option_builds_are_strict_warning_free(target: str, options: tuple[str, ...],
                                                   tmp_path: Path) -> None:
    """Every firmware source with the build options ``options`` (node.c's gravity law,
    agent.c's flange model; node.c's topology change) under -Werror and the strict set, at
    -O2 on the host, -Os for each core."""
    if target == "host":
        gcc, flags = compiler(), ("-O2",)
    else:
        from hil_sim.cortexm import toolchain
        if toolchain.available() is not None:
            unavailable(str(toolchain.available()))
        gcc, flags = toolchain.GCC, (*toolchain.TARGETS[target].flags, *toolchain.COMMON)
    for source in FIRMWARE_C:
        proc = subprocess.run([gcc, *STRICT, *flags, *options,
                               f"-I{cfirmware.C_DIR}", "-c", str(source), "-o",
                               str(tmp_path / f"{source.stem}.o")],
                              capture_output=True, text=True, check=False)
        assert proc.returncode == 0 and proc.stderr == "", (source.name, proc.stderr)
