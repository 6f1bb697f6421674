"""The C firmware (firmware/c/) built with cffi and loaded into this process.

``load()`` compiles firmware/c/*.c with the host's C compiler into an extension module (API
mode), cached under ``~/.cache/softarm-c/`` by a hash of the sources and flags, and returns its
``lib`` (the C functions, called with Python ints) and ``ffi``. The prototypes given to cffi
are read from the headers, so the C sources stay the one definition. Where no compiler or no
cffi is found, ``CBuildError`` says so in one line; under ``CI=true`` the callers (the tests)
turn it into a failure instead of a skip.
"""

from __future__ import annotations

import functools
import hashlib
import importlib.machinery
import importlib.util
import os
import re
import shutil
from collections.abc import Mapping
from pathlib import Path
from types import ModuleType
from typing import Any

C_DIR: Path = Path(__file__).resolve().parents[1] / "firmware" / "c"
#: the simulator's side of the port layer (firmware/c/port.h), built into the same extension
PORT_DIR: Path = Path(__file__).resolve().parent / "c"
CACHE: Path = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "softarm-c"
MODULE_NAME = "_softarm_cfirmware"
#: the extension's compile flags (the strict warning set is tests/test_c_firmware.py's job)
#: (SOFTARM_GRAVITY_LAW=1: the gravity-compensated law and the flange family model are built
#: in, firmware/c/agent.h; a product build may leave them out)
#: (SOFTARM_TOPOLOGY=1: the run-time topology change, firmware/c/node.h)
#: (-O3: integer code, the same results at any level; tests/test_c_*.py check them bit for bit)
CFLAGS: tuple[str, ...] = ("-std=c99", "-O3", "-DSOFTARM_GRAVITY_LAW=1", "-DSOFTARM_TOPOLOGY=1")
#: SOFTARM_C_SANITIZE=1 builds the extension under AddressSanitizer and UBSan instead (its own
#: cache entry; the process must preload the ASan runtime: tests/test_c_node.py does)
SANITIZE_FLAGS: tuple[str, ...] = ("-std=c99", "-O1", "-g", "-DSOFTARM_GRAVITY_LAW=1",
                                   "-DSOFTARM_TOPOLOGY=1",
                                   "-fsanitize=address,undefined",
                                   "-fno-sanitize-recover=all", "-fno-omit-frame-pointer")


def flags() -> tuple[str, ...]:
    """The compile (and link) flags of this process's build."""
    return SANITIZE_FLAGS if os.environ.get("SOFTARM_C_SANITIZE") == "1" else CFLAGS
_PROTOTYPE = re.compile(r"^[a-z_0-9 ]+[ *]\w+\([^;]*\);$", re.MULTILINE)
#: an object-like integer constant (include guards have no value and are left out)
_CONSTANT = re.compile(r"^#define ([A-Z][A-Z_0-9]*)[ \t]+[^\s/]", re.MULTILINE)
#: a struct (or union) definition at the start of a line, up to its closing ``};``
_STRUCT = re.compile(r"^(?:struct|union) \w+ \{.*?^\};", re.MULTILINE | re.DOTALL)
#: a struct type's other name (``typedef struct wide wide_t;``)
_TYPEDEF = re.compile(r"^typedef struct \w+ \w+;$", re.MULTILINE)
_INCLUDE = re.compile(r'^#include "([^"]+)"', re.MULTILINE)
_COMMENT = re.compile(r"/\*.*?\*/", re.DOTALL)
_ARRAY_LENGTH = re.compile(r"\[[^\]]*[A-Za-z_][^\]]*\]")
#: a build option's lines inside a struct (``#if SOFTARM_GRAVITY_LAW`` or ``#if
#: SOFTARM_TOPOLOGY`` .. ``#endif``): this binding builds the options in (CFLAGS), so its cdef
#: keeps the members and drops the lines
_OPTION_LINE = re.compile(r"^#(?:if SOFTARM_GRAVITY_LAW|if SOFTARM_TOPOLOGY|endif)\b.*\n",
                          re.MULTILINE)


#: field kinds that are wiring, not values: a pointer to a const table or codec, a port's
#: function and context; copy_to_c, copy_from_c and differences leave them out (whoever
#: builds the image sets them: hil_sim/cimage.py, hil_sim/cnode.py)
_WIRING: frozenset[str] = frozenset({"pointer", "function"})


class CBuildError(RuntimeError):
    """The C firmware cannot be built or loaded here (the reason in one line)."""


def sources() -> list[Path]:
    """The C sources of the firmware, then of the simulator's port."""
    return sorted(C_DIR.glob("*.c")) + sorted(PORT_DIR.glob("*.c"))


def headers() -> list[Path]:
    """The headers of the firmware and of the simulator's port (their declarations are the
    binding's), each after the headers it includes (cffi needs a struct before its use)."""
    found = {h.name: h for h in sorted(C_DIR.glob("*.h")) + sorted(PORT_DIR.glob("*.h"))}
    ordered: dict[str, Path] = {}
    seen: set[str] = set()

    def visit(name: str) -> None:
        if name in seen or name not in found:
            return
        seen.add(name)  # before its includes: a cycle (guarded in C) cannot recurse
        for included in _INCLUDE.findall(found[name].read_text()):
            visit(included)
        ordered[name] = found[name]

    for name in found:
        visit(name)
    return list(ordered.values())


def declarations() -> str:
    """The headers' integer constants, struct definitions, struct typedefs and function
    prototypes, for cffi's cdef: each constant as ``#define NAME ...`` and each array length
    written with a constant as ``[...]`` (cffi takes the values from the compiler), in header
    order."""
    out: list[str] = []
    for h in headers():
        text = _COMMENT.sub("", h.read_text())
        out += [f"#define {m.group(1)} ..." for m in _CONSTANT.finditer(text)]
        out += [_ARRAY_LENGTH.sub("[...]", _OPTION_LINE.sub("", m.group(0)))
                for m in _STRUCT.finditer(text)]
        out += [m.group(0) for m in _TYPEDEF.finditer(text)]
        out += [_ARRAY_LENGTH.sub("[]", m.group(0)) for m in _PROTOTYPE.finditer(text)]
    return "\n".join(out)


def _digest() -> str:
    h = hashlib.sha256(" ".join(flags()).encode() + b"\0" + declarations().encode())
    for path in sources() + headers():
        h.update(path.name.encode() + b"\0" + path.read_bytes())
    return h.hexdigest()[:16]


@functools.cache
def load() -> tuple[Any, Any]:
    """(lib, ffi) of the C firmware, built now if no cached build matches the sources (once
    per process; a failure is not remembered)."""
    try:
        import cffi
    except ImportError:
        raise CBuildError("the C firmware needs cffi (pip install cffi)") from None
    compiler = os.environ.get("CC", "cc")
    if shutil.which(compiler) is None and shutil.which("gcc") is None:
        raise CBuildError(f"no C compiler found ({compiler!r} or gcc on PATH)")
    out = CACHE / _digest()
    built = sorted(out.glob(f"{MODULE_NAME}*.so"))
    if not built:
        ffi = cffi.FFI()
        ffi.cdef(declarations())
        ffi.set_source(MODULE_NAME, "".join(f'#include "{h.name}"\n' for h in headers()),
                       sources=[str(p) for p in sources()],
                       include_dirs=[str(C_DIR), str(PORT_DIR)], libraries=["m"],
                       extra_compile_args=list(flags()), extra_link_args=list(flags()))
        # each process builds in its own folder and renames the finished extension into the
        # cache (atomic): two processes that miss the cache at once (pytest's workers) never
        # load a half-written file
        work = out / f"build-{os.getpid()}"
        work.mkdir(parents=True, exist_ok=True)
        try:
            ffi.compile(tmpdir=str(work), verbose=False)
        except Exception as exc:  # distutils / setuptools raise their own compile errors
            raise CBuildError(f"cannot build the C firmware: {exc}".splitlines()[0]) from None
        made = sorted(work.glob(f"{MODULE_NAME}*.so"))
        if not made:
            raise CBuildError(f"the C firmware build left no extension in {work}")
        os.replace(made[0], out / made[0].name)
        shutil.rmtree(work, ignore_errors=True)
        built = [out / made[0].name]
    module = _import(built[0])
    return module.lib, module.ffi


def copy_to_c(ffi: Any, cstruct: Any, obj: Any, aliases: Mapping[str, str | None] = {}) -> None:
    """Set every field of the C struct ``cstruct`` (cdata of a struct, or a pointer to one)
    from the attribute of ``obj`` of the same name: the C structs name their fields as the
    Python objects do. ``aliases`` maps a C field name to the attribute's name where C needs
    another (``is_signed`` for ``signed``), or to None for a C-only field (left as it is).
    Lists fill the first len() elements of an array, nested objects nested structs; a field
    that ``obj`` lacks raises AttributeError naming both. Pointer fields (the const tables a
    state struct points to, a port's function) are wiring, not values: left as they are."""
    ctype = ffi.typeof(cstruct)
    if ctype.kind == "pointer":
        ctype = ctype.item
    for name, field in ctype.fields:
        attr = aliases.get(name, name)
        if attr is None or field.type.kind in _WIRING:
            continue
        if not hasattr(obj, attr):
            raise AttributeError(f"{type(obj).__name__} has no {attr!r} for C field {name!r}")
        value = getattr(obj, attr)
        if field.type.kind in ("array", "struct"):
            _fill(ffi, getattr(cstruct, name), field.type, value, aliases)
        else:
            setattr(cstruct, name, int(value))


def _fill(ffi: Any, target: Any, ctype: Any, value: Any, aliases: Mapping[str, str | None]) -> None:
    if ctype.kind == "struct":
        copy_to_c(ffi, target, value, aliases)
    elif ctype.item.kind in ("array", "struct"):
        for k, item in enumerate(value):
            _fill(ffi, target[k], ctype.item, item, aliases)
    else:
        target[0:len(value)] = [int(v) for v in value]


def copy_from_c(ffi: Any, cstruct: Any, obj: Any, aliases: Mapping[str, str | None] = {}
                ) -> None:
    """The reverse of :func:`copy_to_c`: every attribute of ``obj`` named by a C field takes
    the field's value (lists in place, their length kept; nested objects recursively)."""
    ctype = ffi.typeof(cstruct)
    if ctype.kind == "pointer":
        ctype = ctype.item
    for name, field in ctype.fields:
        attr = aliases.get(name, name)
        if attr is None or field.type.kind in _WIRING:
            continue
        if field.type.kind in ("array", "struct"):
            _drain(ffi, getattr(cstruct, name), field.type, getattr(obj, attr), aliases)
        else:
            setattr(obj, attr, int(getattr(cstruct, name)))


def _drain(ffi: Any, source: Any, ctype: Any, value: Any, aliases: Mapping[str, str | None]
           ) -> None:
    if ctype.kind == "struct":
        copy_from_c(ffi, source, value, aliases)
    elif ctype.item.kind in ("array", "struct"):
        for k, item in enumerate(value):
            _drain(ffi, source[k], ctype.item, item, aliases)
    else:
        value[:] = [int(v) for v in source[0:len(value)]]


def differences(ffi: Any, cstruct: Any, obj: Any, aliases: Mapping[str, str | None] = {},
                where: str = "") -> list[str]:
    """Where the C struct and the Python object differ, as ``field[index]: C value != Python
    value`` lines (empty: equal), field by field as :func:`copy_to_c` pairs them; only the
    first len() elements of an array are compared, and each integer modulo the C field's width
    (a 32-bit clock or counter beside an unbounded one, a float32 bit pattern in an int32);
    pointer fields are wiring and left out (what they point to is compared on its own)."""
    ctype = ffi.typeof(cstruct)
    if ctype.kind == "pointer":
        ctype = ctype.item
    out: list[str] = []
    for name, field in ctype.fields:
        attr = aliases.get(name, name)
        if attr is not None and field.type.kind not in _WIRING:
            out += _compare(ffi, getattr(cstruct, name), field.type, getattr(obj, attr),
                            aliases, f"{where}{name}")
    return out


def _compare(ffi: Any, c_value: Any, ctype: Any, value: Any,
             aliases: Mapping[str, str | None], where: str) -> list[str]:
    if ctype.kind == "struct":
        return differences(ffi, c_value, value, aliases, where + ".")
    if ctype.kind == "array":
        out: list[str] = []
        for k, item in enumerate(value):
            out += _compare(ffi, c_value[k], ctype.item, item, aliases, f"{where}[{k}]")
        return out
    mask = (1 << (8 * ffi.sizeof(ctype))) - 1
    if (int(c_value) ^ int(value)) & mask == 0:
        return []
    return [f"{where}: C {int(c_value)} != {int(value)}"]


def _import(path: Path) -> ModuleType:
    loader = importlib.machinery.ExtensionFileLoader(MODULE_NAME, str(path))
    spec = importlib.util.spec_from_file_location(MODULE_NAME, path, loader=loader)
    if spec is None:
        raise CBuildError(f"cannot load {path}")
    module = importlib.util.module_from_spec(spec)
    loader.exec_module(module)
    return module
