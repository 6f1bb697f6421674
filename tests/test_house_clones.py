"""No block of six or more lines stands twice in the code outside the tests (issue 13).

pylint's clone detector ``symilar`` compares every pair of files in firmware/, host/, hil_sim/
and bench/ with comments, docstrings and import lists left out. A repeated block is a second
definition of something: the places should share one function instead.
"""

from __future__ import annotations

import pathlib
import re
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]
PACKAGES = ("firmware", "host", "hil_sim", "bench")
MIN_LINES = 6


def symilar(files: list[pathlib.Path]) -> tuple[int, str]:
    """(duplicated lines, symilar's report) of ``files``."""
    out = subprocess.run(
        [sys.executable, "-m", "pylint.checkers.symilar", "-d", str(MIN_LINES),
         "--ignore-comments", "--ignore-docstrings", "--ignore-imports", *map(str, files)],
        capture_output=True, text=True, check=True).stdout
    found = re.search(r"TOTAL lines=\d+ duplicates=(\d+)", out)
    assert found, f"symilar printed no total:\n{out}"
    return int(found.group(1)), out


def test_the_detector_finds_a_repeated_block(tmp_path: pathlib.Path):
    block = "".join(f"    total += values[{i}] * {i + 1}\n" for i in range(MIN_LINES))
    for name in ("a.py", "b.py"):
        (tmp_path / name).write_text(f"def {name[0]}(values):\n    total = 0\n{block}"
                                     "    return total\n")
    duplicated, _ = symilar(sorted(tmp_path.glob("*.py")))
    assert duplicated >= MIN_LINES


def test_no_block_of_six_lines_is_repeated_outside_the_tests():
    files = sorted(p for package in PACKAGES for p in (ROOT / package).rglob("*.py"))
    assert len(files) > 50
    duplicated, report = symilar(files)
    assert duplicated == 0, f"repeated blocks:\n{report}"
