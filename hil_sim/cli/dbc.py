"""``softarm dbc``: regenerate (or check) the DBC files and docs/protocol.md.

The files come from the one frame definition in firmware/frames.py (host/bus/dbcgen.py renders
them). ``--check`` writes nothing and exits 1 if any file differs from the generated text.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from firmware import frames
from hil_sim.outputs import check_file_out, check_out
from host.bus import dbcgen


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``softarm dbc``."""
    parser.add_argument("--modules", type=int, default=frames.DEFAULT_MODULES, metavar="N",
                        help=f"number of modules 1..{frames.MAX_MODULES} "
                             f"(default {frames.DEFAULT_MODULES}, the checked-in files)")
    parser.add_argument("--out", type=Path, default=None, metavar="DIR",
                        help="directory for the DBC files (default: the repository's dbc/)")
    parser.add_argument("--docs", type=Path, default=None, metavar="FILE",
                        help="protocol document (default: docs/protocol.md of the repository, "
                             "or DIR/protocol.md with --out)")
    parser.add_argument("--check", action="store_true",
                        help="compare instead of writing; exit 1 if a file differs")


def run(args: argparse.Namespace) -> int:
    """Regenerate or check; 0 = written / up to date, 1 = differs, 2 = bad input."""
    if not 1 <= args.modules <= frames.MAX_MODULES:
        raise ValueError(f"--modules must be in 1..{frames.MAX_MODULES}, got {args.modules}")
    if args.out is not None:
        check_out(args.out)
    dbc_dir = args.out if args.out is not None else dbcgen.REPO_ROOT / "dbc"
    if args.docs is not None:
        check_file_out(args.docs, "--docs")
        doc_path = args.docs
    elif args.out is not None:
        doc_path = args.out / dbcgen.DOC_FILE
    else:
        doc_path = dbcgen.REPO_ROOT / "docs" / dbcgen.DOC_FILE
    if args.check:
        bad = dbcgen.differing(args.modules, dbc_dir, doc_path)
        for path in bad:
            print(f"differs from the generated text: {path}")
        if not bad:
            print(f"up to date ({args.modules} modules)")
        return 1 if bad else 0
    for path in dbcgen.write(args.modules, dbc_dir, doc_path):
        print(f"wrote {path}")
    return 0
