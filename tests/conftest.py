"""Suite layout: the wall-clock tests run one after another, first, in one worker.

The suite runs on two workers (pytest-xdist, ``-n 2 --dist loadgroup`` in pyproject.toml): the
simulated-time tests are CPU-bound and independent, the wall-clock tests measure the machine
(``--time-scale auto``) and must not share it with each other. So every test of a wall-clock
file is in the xdist group ``wallclock`` (one worker runs the whole group, in file order) and
that group comes first, so that its long runs overlap the other worker's simulated-time tests
(which the calibration sees as a busy CPU, and adapts to).

Wall-clock tests record their timing (time scale, margin, missed deadlines) as the
``timing`` user property; the terminal summary lists them for passing tests too.
"""

from __future__ import annotations

import pytest

#: test files that run in wall-clock time (file name prefixes)
WALL_CLOCK: tuple[str, ...] = ("test_livefaults", "test_runtime_", "test_vcan_")


def _wall_clock(item: pytest.Item) -> bool:
    return item.path.name.startswith(WALL_CLOCK)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Group the wall-clock tests (``xdist_group("wallclock")``) and run them first."""
    wall = [item for item in items if _wall_clock(item)]
    for item in wall:
        item.add_marker(pytest.mark.xdist_group("wallclock"))
    items[:] = wall + [item for item in items if not _wall_clock(item)]


def pytest_terminal_summary(terminalreporter) -> None:
    """One line per wall-clock test that recorded its timing."""
    lines = [f"{report.nodeid}: {value}"
             for outcome in ("passed", "failed")
             for report in terminalreporter.stats.get(outcome, [])
             if getattr(report, "when", "") == "call"
             for name, value in getattr(report, "user_properties", []) if name == "timing"]
    if lines:
        terminalreporter.write_sep("-", "wall-clock timing (time scale chosen by calibration)")
        for line in lines:
            terminalreporter.write_line(line)
