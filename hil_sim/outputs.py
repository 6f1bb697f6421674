"""Output folders that a failed or interrupted run never destroys.

A run writes into a fresh staging folder beside ``--out`` (``.NAME.staging-PID``). When it
completes, each of its files replaces the file of that name in ``--out`` (one rename each; files
of ``--out`` that the run did not write, the user's own or an earlier run's, stay). When it is
interrupted (Ctrl-C), its files go to ``NAME.interrupted`` beside ``--out`` instead, so the last
complete run stays where it was; when it fails with an error, the staging folder is removed.
Either way ``--out`` holds the last complete run's files.
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

#: suffix of the folder beside --out that an interrupted run's files go to
INTERRUPTED_SUFFIX = ".interrupted"


def check_out(out: Path, option: str = "--out") -> None:
    """ValueError naming ``option`` if ``out`` cannot be an output folder (it is a file, or
    its parent cannot be created or written)."""
    if out.exists() and not out.is_dir():
        raise ValueError(f"{option}: {out} is a file, not a folder")
    parent = out.resolve().parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ValueError(f"{option}: cannot create {parent}: {exc.strerror}") from None
    if not parent.is_dir():
        raise ValueError(f"{option}: {parent} is not a folder")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise ValueError(f"{option}: cannot write in {parent}")


def check_file_out(path: Path, option: str) -> None:
    """ValueError naming ``option`` if ``path`` cannot be written as a file (it is a folder,
    or its folder does not exist or cannot be written)."""
    if path.is_dir():
        raise ValueError(f"{option}: {path} is a folder, not a file")
    parent = path.resolve().parent
    if not parent.is_dir():
        raise ValueError(f"{option}: no folder {parent}")
    if not os.access(parent, os.W_OK | os.X_OK) or (path.exists()
                                                     and not os.access(path, os.W_OK)):
        raise ValueError(f"{option}: cannot write {path}")


def interrupted_path(out: Path) -> Path:
    """Where an interrupted run's files go: ``NAME.interrupted`` beside ``out``."""
    out = resolved_out(out)
    return out.with_name(out.name + INTERRUPTED_SUFFIX)


@contextmanager
def staged_output(out: Path) -> Iterator[Path]:
    """Yield a fresh staging folder for a run that will end up in ``out``.

    Normal exit: each file of the staging folder replaces its namesake in ``out`` (the other
    files of ``out`` stay). KeyboardInterrupt: the staging folder becomes ``NAME.interrupted``
    (replacing an older one) and the interrupt propagates. Any other exception: the staging
    folder is removed and the exception propagates.
    """
    out = resolved_out(out)
    check_out(out)
    staging = out.with_name(f".{out.name}.staging-{os.getpid()}")
    shutil.rmtree(staging, ignore_errors=True)
    staging.mkdir()
    try:
        yield staging
    except KeyboardInterrupt:
        stopped = interrupted_path(out)
        shutil.rmtree(stopped, ignore_errors=True)  # an earlier interrupted run's
        os.replace(staging, stopped)
        raise
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    out.mkdir(exist_ok=True)
    for path in sorted(staging.iterdir()):
        os.replace(path, out / path.name)
    staging.rmdir()


def resolved_out(out: Path, option: str = "--out") -> Path:
    """``out`` as an absolute path (``.`` and ``..`` resolved, links followed); ValueError for
    the root folder, which has no name to stage beside."""
    path = out.expanduser().resolve()
    if path.parent == path:
        raise ValueError(f"{option}: {out} cannot be an output folder (give a folder in it)")
    return path
