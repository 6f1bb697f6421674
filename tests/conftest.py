"""Suite layout: the wall-clock tests run one after another, first, in one worker, on CPUs of
their own.

The suite runs on two workers (pytest-xdist, ``-n 2 --dist loadgroup`` in pyproject.toml): the
simulated-time tests are CPU-bound and independent, the wall-clock tests measure the machine
(``--time-scale auto``) and must not share it with each other. So every test of a wall-clock
file is in the xdist group ``wallclock`` (one worker runs the whole group, in file order) and
that group comes first, so that its long runs overlap the other worker's simulated-time tests.

A calibration holds only while the machine stays as it was measured, and simulated-time tests
that start and stop beside a run change it (measured: a udp run calibrated while the other
worker was between tests missed 13 % of its plant steps; the emulated guest 36-77 %). So
with two or more workers and CPUs, the CPUs are split while the wall-clock group runs: its
tests (and everything they start: launches, QEMU) run on every CPU but the first, and the
simulated-time tests that start meanwhile on the first only (a marker file says that the
group runs). After the group, every test has every CPU again.

A test marked ``alone`` (the emulated vcan launch: its guest needs both host CPUs, and on one
its plant missed 32 % of its steps at the scale calibrated for one) has the machine to
itself: it announces that it waits, waits until no simulated-time test runs, and runs on
every CPU; a simulated-time test that would start meanwhile waits until it is done. (Each
worker keeps a "busy" file while a simulated-time test runs; the handshake is: the test sets
its busy file, then looks for the announcement; the ``alone`` test announces, then waits for
the busy files to go.)

Wall-clock tests record their timing (time scale, margin, missed deadlines) as the
``timing`` user property; the terminal summary lists them for passing tests too.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import pytest
from c_checks import core  # noqa: F401 - the C firmware fixture of tests/test_c_*.py

#: test files that run in wall-clock time (file name prefixes)
WALL_CLOCK: tuple[str, ...] = ("test_livefaults", "test_runtime_", "test_vcan_")


#: the CPUs this worker was given (before any test pinned it)
CPUS: tuple[int, ...] = tuple(sorted(os.sched_getaffinity(0)))
RUN: str = os.environ.get("PYTEST_XDIST_TESTRUNUID", "serial")
WORKER: str = os.environ.get("PYTEST_XDIST_WORKER", "master")
#: present while some worker runs the wall-clock group of this run
MARKER: Path = Path(f"/tmp/softarm-wallclock-{RUN}")
#: present while an ``alone`` test waits for or has the machine
ALONE: Path = Path(f"/tmp/softarm-alone-{RUN}")
#: one file per worker while it runs a simulated-time test
BUSY: Path = Path(f"/tmp/softarm-busy-{RUN}")
#: how often a waiting test looks again [s], and how long it waits at most [s]
POLL_S: float = 0.2
WAIT_S: float = 1800.0


def _wall_clock(item: pytest.Item | None) -> bool:
    return item is not None and item.path.name.startswith(WALL_CLOCK)


def _split_cpus() -> bool:
    """True if the CPUs are split between the wall-clock group and the other tests."""
    return int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1")) >= 2 and len(CPUS) >= 2


def _alone(item: pytest.Item | None) -> bool:
    return item is not None and item.get_closest_marker("alone") is not None


def _wait_until(done, what: str) -> None:
    """Poll ``done()`` every POLL_S until it is true; RuntimeError after WAIT_S."""
    deadline = time.monotonic() + WAIT_S
    while not done():
        if time.monotonic() > deadline:
            raise RuntimeError(f"waited {WAIT_S:.0f} s for {what}")
        time.sleep(POLL_S)


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line("markers", "alone: the test has the whole machine to itself "
                            "(tests/conftest.py)")


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_setup(item: pytest.Item) -> None:
    """Pin this worker (and what the test starts) to its share of the CPUs; an ``alone`` test
    waits for the machine, a simulated-time test for the end of an ``alone`` one."""
    if not _split_cpus():
        return
    busy = BUSY / WORKER
    if _alone(item):
        ALONE.touch()
        _wait_until(lambda: not any(BUSY.glob("*")), "the simulated-time tests to pause")
        os.sched_setaffinity(0, CPUS)
    elif _wall_clock(item):
        MARKER.touch()
        os.sched_setaffinity(0, CPUS[1:])
    else:
        BUSY.mkdir(exist_ok=True)
        while True:
            busy.touch()
            if not ALONE.exists():
                break
            busy.unlink()
            _wait_until(lambda: not ALONE.exists(), "an 'alone' test to end")
        os.sched_setaffinity(0, CPUS[:1] if MARKER.exists() else CPUS)


def pytest_runtest_teardown(item: pytest.Item, nextitem: pytest.Item | None) -> None:
    """A simulated-time test is no longer busy; after the last ``alone`` test the others may
    run again, and after the group's last test they may have every CPU again."""
    if not _split_cpus():
        return
    if not _wall_clock(item):
        (BUSY / WORKER).unlink(missing_ok=True)
        return
    if _alone(item) and not _alone(nextitem):
        ALONE.unlink(missing_ok=True)
    if not _wall_clock(nextitem):
        MARKER.unlink(missing_ok=True)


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
