"""Builds the plant kernel (plant_kernel.c, plant_period.c) into a cffi extension and loads it.

``load()`` compiles the sources with the host's C compiler (cffi API mode) into
``~/.cache/softarm-plant/<hash of source, header and flags>/`` on first use and returns the
extension's ``(lib, ffi)``. cffi's declarations are the header itself (comments and the include
guard left out), so the header stays the one definition. Each process builds in a folder of its
own and renames the finished extension into the cache, so two processes that miss the cache at
once (pytest's workers) never load a half-written file. Where cffi or a compiler is missing, or
the build fails, ``KernelBuildError`` gives the reason in one line.
"""

from __future__ import annotations

import functools
import hashlib
import importlib.machinery
import importlib.util
import os
import re
import shutil
from pathlib import Path
from typing import Any

KERNEL_DIR: Path = Path(__file__).resolve().parent
#: the integrator step (plant_kernel.c) and the whole plant period around it (plant_period.c)
SOURCES: tuple[Path, ...] = (KERNEL_DIR / "plant_kernel.c", KERNEL_DIR / "plant_period.c")
HEADER: Path = KERNEL_DIR / "plant_kernel.h"
CACHE: Path = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "softarm-plant"
MODULE_NAME = "_softarm_plant_kernel"
#: the extension's flags: strict ISO C99 floating point (no fast-math, no FMA contraction), so
#: the kernel rounds like the numpy plant up to the order of operations; -O3 (inlining and
#: unrolling of the 3- and 6-vector helpers) rounds as -O2 does: IEEE semantics are kept
#: without -ffast-math (bench/bench_closed_loop.py's "same frames" column checks it)
CFLAGS: tuple[str, ...] = ("-std=c99", "-O3", "-ffp-contract=off")
#: the warning set the kernel's source is held to (tests/test_plant_kernel.py compiles it so;
#: cffi's generated wrapper is not written for it)
STRICT: tuple[str, ...] = ("-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic",
                           "-Wconversion", "-Wshadow")

_COMMENT = re.compile(r"/\*.*?\*/", re.DOTALL)


class KernelBuildError(RuntimeError):
    """The plant kernel cannot be built or loaded here (the reason in one line)."""


def declarations() -> str:
    """The header's declarations for cffi's cdef: without comments and preprocessor lines."""
    text = _COMMENT.sub("", HEADER.read_text())
    return "\n".join(line for line in text.splitlines() if not line.lstrip().startswith("#"))


def cache_folder() -> Path:
    """The cache folder of this source, header and flags."""
    digest = hashlib.sha256(" ".join(CFLAGS).encode())
    for path in (*SOURCES, HEADER):
        digest.update(b"\0" + path.read_bytes())
    return CACHE / digest.hexdigest()[:16]


def _compile(folder: Path) -> Path:
    """Build the extension in a folder of this process's own; rename it into ``folder``."""
    import cffi

    ffi = cffi.FFI()
    ffi.cdef(declarations())
    ffi.set_source(MODULE_NAME, f'#include "{HEADER.name}"', sources=[str(s) for s in SOURCES],
                   include_dirs=[str(KERNEL_DIR)], libraries=["m"],
                   extra_compile_args=list(CFLAGS))
    work = folder / f"build-{os.getpid()}"
    work.mkdir(parents=True, exist_ok=True)
    try:
        ffi.compile(tmpdir=str(work), verbose=False)
        made = sorted(work.glob(f"{MODULE_NAME}*.so"))
        if not made:
            raise KernelBuildError(f"the plant kernel build left no extension in {work}")
        target = folder / made[0].name
        os.replace(made[0], target)  # atomic: a reader sees no file or the whole one
    except KernelBuildError:
        raise
    except Exception as exc:  # setuptools / distutils raise their own compile errors
        raise KernelBuildError(f"cannot build the plant kernel: {exc}".splitlines()[0]) from None
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return target


@functools.cache
def load() -> tuple[Any, Any]:
    """(lib, ffi) of the plant kernel, built now if no cached build matches (once per
    process; a failure is not remembered)."""
    if importlib.util.find_spec("cffi") is None:
        raise KernelBuildError("the C plant kernel needs cffi (pip install cffi)")
    folder = cache_folder()
    built = sorted(folder.glob(f"{MODULE_NAME}*.so"))
    if built:
        path = built[0]
    else:
        compiler = os.environ.get("CC", "cc")
        if shutil.which(compiler) is None and shutil.which("gcc") is None:
            raise KernelBuildError(f"no C compiler found ({compiler!r} or gcc on PATH)")
        path = _compile(folder)
    loader = importlib.machinery.ExtensionFileLoader(MODULE_NAME, str(path))
    spec = importlib.util.spec_from_file_location(MODULE_NAME, path, loader=loader)
    if spec is None:
        raise KernelBuildError(f"cannot load the plant kernel from {path}")
    module = importlib.util.module_from_spec(spec)
    loader.exec_module(module)
    return module.lib, module.ffi
