"""Cross-builds of the C firmware for Cortex-M0+ and Cortex-M4F with arm-none-eabi-gcc.

``firmware_library(target)`` compiles firmware/c/*.c (and the simulator port's outbox,
hil_sim/c/sim_port.c) with the strict warning set at ``-Os`` into a static library, cached
under ``~/.cache/softarm-cortexm/`` by a hash of sources, headers and flags; extra C files
(the centralized baseline) are objects of their own beside it (``extra_object``), so the
library is built once per core. ``link(target, image_c, keep)`` compiles one generated node
image (hil_sim/cortexm/image.py) and links it with that library, libc's memcpy/memset and libgcc's
helpers (the M0+ has no 64-bit multiply or divide: ``__aeabi_lmul``, ``__aeabi_ldivmod``...)
into an ELF with flash at 0x0000_0000 and RAM at 0x2000_0000 (hil_sim/cortexm/c/image.ld).
Unused functions are dropped (``--gc-sections``), as a product build would.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path

from hil_sim import cfirmware

HERE = Path(__file__).resolve().parent
EMU_C = HERE / "c"
CACHE = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "softarm-cortexm"
GCC = "arm-none-eabi-gcc"
#: the host build's strict warning set (tests/test_c_fixmath.py), on the firmware's sources
STRICT: tuple[str, ...] = ("-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic",
                           "-Wconversion", "-Wshadow")
#: every object: size-optimised, one section per function and object (for --gc-sections)
COMMON: tuple[str, ...] = ("-Os", "-ffunction-sections", "-fdata-sections")


class CrossBuildError(RuntimeError):
    """The cross toolchain is missing or a build failed (the reason in one line)."""


@dataclass(frozen=True)
class Target:
    """A core: gcc's flags, unicorn's CPU model name and the clock of the table's part."""

    name: str
    flags: tuple[str, ...]
    unicorn_cpu: str
    clock_hz: int


TARGETS: dict[str, Target] = {
    "m0plus": Target("Cortex-M0+", ("-mcpu=cortex-m0plus", "-mthumb"),
                     "UC_CPU_ARM_CORTEX_M0", 48_000_000),
    "m4f": Target("Cortex-M4F", ("-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16",
                                 "-mfloat-abi=hard"), "UC_CPU_ARM_CORTEX_M4", 168_000_000),
}


def available() -> str | None:
    """None if the cross compiler is on PATH, else why not (one line)."""
    if shutil.which(GCC) is None:
        return (f"no {GCC} on PATH (Debian: apt-get install gcc-arm-none-eabi "
                "libnewlib-arm-none-eabi)")
    return None


def firmware_sources() -> list[Path]:
    """The firmware's C files, the simulator's outbox port, the emulator's port."""
    return (sorted(cfirmware.C_DIR.glob("*.c")) + [cfirmware.PORT_DIR / "sim_port.c",
                                                   EMU_C / "emu_port.c"])


def _run(args: list[str]) -> None:
    done = subprocess.run(args, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        message = (done.stderr or done.stdout).strip().splitlines() or [str(done.returncode)]
        raise CrossBuildError(f"{Path(args[0]).name} failed: "
                              + "\n".join(line[:300] for line in message[:6]))


def _include_flags() -> list[str]:
    return [f"-I{cfirmware.C_DIR}", f"-I{cfirmware.PORT_DIR}", f"-I{EMU_C}",
            "-include", str(EMU_C / "emu_port.h")]


def _headers() -> list[Path]:
    """Every header a cross-built source may include."""
    return (sorted(cfirmware.C_DIR.glob("*.h")) + sorted(EMU_C.glob("*.h"))
            + sorted(cfirmware.PORT_DIR.glob("*.h")))


def _digest(flags: list[str], sources: list[Path]) -> str:
    digest = hashlib.sha256(" ".join(flags).encode())
    for path in sources + _headers():
        digest.update(path.name.encode() + b"\0" + path.read_bytes())
    return digest.hexdigest()[:16]


def firmware_library(key: str, options: tuple[str, ...] = ()) -> Path:
    """The static library of the firmware for TARGETS[key] (built now if not cached), with
    the build options ``options`` (``-DSOFTARM_TOPOLOGY=1``: firmware/c/node.h)."""
    reason = available()
    if reason:
        raise CrossBuildError(reason)
    target = TARGETS[key]
    sources = firmware_sources()
    flags = [*target.flags, *COMMON, *STRICT, *options]
    out = CACHE / f"{key}-{_digest(flags, sources)}"
    library = out / "libsoftarm.a"
    if library.exists():
        return library
    work = out / f"build-{os.getpid()}"  # per process; the finished library is renamed in
    work.mkdir(parents=True, exist_ok=True)
    objects = []
    for source in sources:
        obj = work / f"{source.stem}.o"
        _run([GCC, *flags, *_include_flags(), "-c", str(source), "-o", str(obj)])
        objects.append(str(obj))
    partial = work / "libsoftarm.a"
    _run(["arm-none-eabi-ar", "rcs", str(partial), *objects])
    os.replace(partial, library)
    shutil.rmtree(work, ignore_errors=True)
    return library


def extra_object(key: str, source: Path) -> Path:
    """``source`` (beside the firmware, e.g. the centralized baseline) compiled for
    TARGETS[key] as the library's files are, cached by its bytes, the flags and the headers:
    linked beside the firmware's library, which it leaves as it is."""
    target = TARGETS[key]
    flags = [*target.flags, *COMMON, *STRICT]
    obj = CACHE / f"{key}-{source.stem}-{_digest(flags, [source])}.o"
    if not obj.exists():
        obj.parent.mkdir(parents=True, exist_ok=True)
        partial = obj.with_suffix(f".{os.getpid()}.o")  # renamed in when complete
        _run([GCC, *flags, *_include_flags(), "-c", str(source), "-o", str(partial)])
        os.replace(partial, obj)
    return obj


def link(key: str, image_c: Path, keep: tuple[str, ...], extra: tuple[Path, ...] = (),
         options: tuple[str, ...] = ()) -> Path:
    """Compile ``image_c`` for TARGETS[key] and link it with ``extra`` C files (each
    :func:`extra_object`) and the firmware (built with ``options``: :func:`firmware_library`)
    into ``image_c``'s folder as ``<stem>.<key>.elf``; the functions and objects named in
    ``keep`` (and what they reach) stay, the rest is garbage-collected."""
    target = TARGETS[key]
    library = firmware_library(key, options)
    extras = [str(extra_object(key, source)) for source in extra]
    obj = image_c.with_suffix(f".{key}.o")
    elf = image_c.with_suffix(f".{key}.elf")
    _run([GCC, *target.flags, *COMMON, *options, "-std=c99", "-Wall", "-Wextra", "-Werror",
          *_include_flags(), "-c", str(image_c), "-o", str(obj)])
    _run([GCC, *target.flags, "-nostartfiles", "-nostdlib", "-Wl,--gc-sections",
          f"-T{EMU_C / 'image.ld'}", *[f"-Wl,--undefined={name}" for name in keep],
          str(obj), *extras, str(library), "-lc", "-lgcc", "-o", str(elf)])
    return elf


def section_sizes(elf: Path) -> dict[str, int]:
    """Bytes of .text, .rodata, .data and .bss of a linked image."""
    done = subprocess.run(["arm-none-eabi-size", "-A", str(elf)], capture_output=True,
                          text=True, check=True)
    sizes = {".text": 0, ".rodata": 0, ".data": 0, ".bss": 0}
    for line in done.stdout.splitlines():
        parts = line.split()
        if len(parts) >= 2 and parts[0] in sizes:
            sizes[parts[0]] = int(parts[1])
    return sizes
