"""What every test of the C firmware (tests/test_c_*.py) shares: the skip/fail rule, the built
core as a fixture, and the random int32 inputs."""

from __future__ import annotations

import fcntl
import functools
import hashlib
import os
import random
import shutil
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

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


def pytest_under_sanitizers(test_file: Path, selection: str) -> subprocess.CompletedProcess:
    """``pytest -k selection`` on ``test_file`` in a child process whose C firmware is built
    with -fsanitize=address,undefined (SOFTARM_C_SANITIZE=1, the ASan runtime preloaded);
    unavailable where gcc has no ASan runtime."""
    runtime = subprocess.run(["gcc", "-print-file-name=libasan.so"], capture_output=True,
                             text=True, check=False).stdout.strip()
    if not Path(runtime).is_file():
        unavailable(f"no AddressSanitizer runtime (gcc -print-file-name=libasan.so: {runtime!r})")
    env = dict(os.environ, SOFTARM_C_SANITIZE="1", LD_PRELOAD=runtime,
               ASAN_OPTIONS="detect_leaks=0")
    return subprocess.run([sys.executable, "-m", "pytest", "-q", "-n", "0", "-p",
                           "no:cacheprovider", str(test_file), "-k", selection],
                          cwd=test_file.resolve().parents[1], env=env, capture_output=True,
                          text=True, timeout=900, check=False)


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


class Stream:
    """The pseudo-random stream of the sanitizer drivers, tests/c/stream.h (xorshift64 from its
    fixed seed), drawn in Python so that a test recomputes a driver's checksum with the Python
    firmware. The tests of each module extend it with that driver's own draws."""

    MASK = (1 << 64) - 1

    def __init__(self) -> None:
        self.state = 0x2545F4914F6CDD1D

    def u64(self) -> int:
        """next_u64()."""
        x = self.state
        x ^= (x << 13) & self.MASK
        x ^= x >> 7
        x ^= (x << 17) & self.MASK
        self.state = x
        return x

    def value(self) -> int:
        """next_value(): 32 uniform bits as an int32, shifted right by 0..31."""
        v = self.u64() & 0xFFFFFFFF
        v = v - (1 << 32) if v >= 1 << 31 else v
        return v >> (self.u64() % 32)

    def values(self, n: int) -> list[int]:
        """fill(): ``n`` values."""
        return [self.value() for _ in range(n)]

    def not_min(self) -> int:
        """A value, INT32_MIN moved to INT32_MIN + 1."""
        v = self.value()
        return v + 1 if v == I32_MIN else v


def build_white_box(tmp_path_factory: pytest.TempPathFactory, name: str, cdef: str,
                    includes: tuple[str, ...], wrappers: str, sources: tuple[str, ...]):
    """(lib, ffi) of an extension ``name`` that includes the firmware's ``includes`` (C files:
    their static helpers become visible) and ``wrappers`` (C functions declared in ``cdef``
    that call them), linked with the firmware's ``sources``: how the tests reach paths the
    public functions cannot."""
    import importlib.machinery
    import importlib.util

    import cffi

    from hil_sim import cfirmware

    ffi = cffi.FFI()
    ffi.cdef(cdef)
    ffi.set_source(name, "".join(f'#include "{c}"\n' for c in includes) + wrappers,
                   sources=[str(cfirmware.C_DIR / c) for c in sources],
                   include_dirs=[str(cfirmware.C_DIR)], extra_compile_args=["-std=c99", "-O2"])
    out = tmp_path_factory.mktemp(name)
    try:
        ffi.compile(tmpdir=str(out), verbose=False)
    except Exception as exc:  # distutils / setuptools raise their own compile errors
        unavailable(f"cannot build the white-box helpers {name}: {exc}".splitlines()[0])
    path = next(out.glob(f"{name}*.so"))
    loader = importlib.machinery.ExtensionFileLoader(name, str(path))
    module = importlib.util.module_from_spec(importlib.util.spec_from_file_location(
        name, path, loader=loader))
    loader.exec_module(module)
    return module.lib, module.ffi


def compiler() -> str:
    """The C compiler ($CC, else gcc); unavailable() if there is none."""
    found = shutil.which(os.environ.get("CC", "gcc")) or shutil.which("gcc")
    if found is None:
        unavailable("no C compiler")
    return found


#: the sanitizer build's compile flags (every object and driver; linked with the same)
SANITIZE: tuple[str, ...] = ("-std=c99", "-O1", "-g", "-DSOFTARM_GRAVITY_LAW=1",
                             "-DSOFTARM_TOPOLOGY=1",
                             "-fsanitize=address,undefined",
                             "-fno-sanitize-recover=all")
#: the sanitized objects of the C sources, one file per content (see sanitized_objects)
OBJECT_CACHE: Path = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / \
    "softarm-c" / "sanitized-objects"


@functools.cache
def _version(gcc: str) -> str:
    """``gcc --version``'s first line (a compiler upgraded in place builds new objects)."""
    out = subprocess.run([gcc, "--version"], capture_output=True, text=True, check=False)
    return out.stdout.split("\n", 1)[0]


def _object_digest(gcc: str, source: Path, headers: list[Path]) -> str:
    """A hash of what one sanitized object depends on: the compiler (its path and version),
    the flags, the source's bytes and every header it could include (the include folder's and
    the source's own folder's, by name and bytes: a copy of the sources in another folder,
    such as tests/test_c_rx_check.py's mutant, shares the objects of its unchanged files)."""
    h = hashlib.sha256("\0".join([gcc, _version(gcc), *SANITIZE]).encode())
    h.update(b"\0" + source.name.encode() + b"\0" + source.read_bytes())
    for header in headers:
        h.update(b"\0" + header.name.encode() + b"\0" + header.read_bytes())
    return h.hexdigest()[:20]


def sanitized_objects(sources: list[Path], include: Path) -> list[Path]:
    """The objects of ``sources`` compiled under ASan and UBSan with ``-I include``, each
    built once per content (compiler, flags, source, headers) and cached in OBJECT_CACHE, so
    that the sanitizer drivers of a session (and of later sessions) link the same objects
    instead of recompiling every source per driver. Safe with pytest's workers: a worker that
    misses the cache waits for the cache's lock, compiles into files of its own and renames
    them into place (atomic); the other, after the lock, finds them built. A compile error
    fails the test with the compiler's message."""
    gcc = compiler()
    folders = {include, *(s.parent for s in sources)}
    headers = sorted((h for folder in folders for h in folder.glob("*.h")),
                     key=lambda h: (h.name, str(h)))
    OBJECT_CACHE.mkdir(parents=True, exist_ok=True)
    objects = [OBJECT_CACHE / f"{s.stem}-{_object_digest(gcc, s, headers)}.o" for s in sources]
    missing = [(s, o) for s, o in zip(sources, objects, strict=True) if not o.exists()]
    if missing:
        with open(OBJECT_CACHE / "lock", "w") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            for source, obj in missing:
                if obj.exists():  # built by the worker that held the lock before
                    continue
                part = obj.with_suffix(f".{os.getpid()}.o")
                build = subprocess.run([gcc, *SANITIZE, f"-I{include}", "-c", str(source),
                                        "-o", str(part)],
                                       capture_output=True, text=True, check=False)
                assert build.returncode == 0, build.stderr
                os.replace(part, obj)
    return objects


def run_driver(driver: str, tmp_path: Path, *args: str, c_dir: Path | None = None) -> str:
    """Build tests/c/<driver>.c with the C core (the .c files of ``c_dir``, by default the
    firmware's and the simulator port's) under ASan and UBSan, run it with ``args`` and return
    its standard output (a failure or any sanitizer report fails the test). The core's
    objects come from sanitized_objects (built once per content); the driver is compiled and
    linked with them here, with libm (the simulator port's plant I/O takes square roots)."""
    from hil_sim import cfirmware

    sources = sorted(c_dir.glob("*.c")) if c_dir is not None else cfirmware.sources()
    include = c_dir if c_dir is not None else cfirmware.C_DIR
    exe = tmp_path / driver
    gcc = compiler()
    objects = sanitized_objects(sources, include)  # compiling needs no sanitizer runtime
    build = subprocess.run([gcc, *SANITIZE, f"-I{include}", *map(str, objects),
                            str(Path(__file__).parent / "c" / f"{driver}.c"), "-o", str(exe),
                            "-lm"],
                           capture_output=True, text=True, check=False)
    if build.returncode != 0 and "asan" in build.stderr.lower():
        unavailable(f"no sanitizer runtime: {build.stderr.splitlines()[0]}")
    assert build.returncode == 0, build.stderr
    run = subprocess.run([str(exe), *args], capture_output=True, text=True, timeout=300,
                         check=False)
    assert run.returncode == 0 and run.stderr == "", run.stderr
    return run.stdout


def count_mismatches(c_result: Callable, python_result: Callable, cases) -> tuple[int, list]:
    """(inputs compared, the inputs where ``c_result(inputs)`` and ``python_result(inputs)``
    differ)."""
    count = 0
    bad = []
    for inputs in cases:
        count += 1
        if c_result(inputs) != python_result(inputs):
            bad.append(inputs)
    return count, bad


def random_cases(domain: dict, name: str, samples: int):
    """``samples`` inputs of function ``name`` from its ``domain`` draw, seeded by its name."""
    r = random.Random(f"{name}/15")
    return (domain[name](r) for _ in range(samples))
