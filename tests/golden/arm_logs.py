"""Recorded digests of the candump ``arm.log`` of one closed-loop run per strategy.

The digests pin the arm's behaviour bit for bit: the firmware's integer arithmetic, the frame
layouts, the bus model's timing and the plant's float64 arithmetic (numpy on this machine kind).
A change that means to alter behaviour re-records them and says so in its commit::

    python3 -m tests.golden.arm_logs record

First recorded at commit 6091013, before the host/ packages were reorganised (issue 13), and
unchanged through it; re-recorded when HostCommand gained its CommandCheck and the leader its
two-frame target confirmation (issue 14: the commands' bytes and the target's adoption one host
period later changed the logs); re-recorded when ModuleStatus gained BootCount (issue 19: the
status frames' bytes changed, every other frame's data stayed equal, 48 of 1100 frames of the
consensus run moved by at most 4 us, the status frames' bit stuffing).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import pathlib
import sys
import tempfile

from hil_sim.closed_loop import ClosedLoop
from hil_sim.scenario import load_scenario
from host.bus.logger import BusLogger

ROOT = pathlib.Path(__file__).resolve().parents[2]
DIGESTS = pathlib.Path(__file__).with_name("arm_logs.json")
#: one scenario per strategy, and the simulated seconds of each run
SCENARIOS = ("paper_3_consensus.toml", "paper_3_bipartite.toml", "paper_3_formation.toml")
DURATION_S = 2.0


def arm_log_digest(scenario: str, out: pathlib.Path) -> str:
    """sha256 of the candump arm.log that `softarm run` writes for ``scenario`` (DURATION_S)."""
    cfg, _ = load_scenario(ROOT / "scenarios" / scenario)
    cfg = dataclasses.replace(cfg, duration_s=DURATION_S)
    path = out / f"{scenario}.log"
    logger = BusLogger(None, [path], quiet=True, channel_map={"arm": 0})
    try:
        ClosedLoop(cfg, tap=logger.handle).run()
    finally:
        logger.close()
    return hashlib.sha256(path.read_bytes()).hexdigest()


def recorded() -> dict[str, str]:
    """The recorded digests, by scenario file name."""
    return json.loads(DIGESTS.read_text())


def record() -> None:
    """Re-record every digest from the current tree."""
    with tempfile.TemporaryDirectory() as tmp:
        digests = {name: arm_log_digest(name, pathlib.Path(tmp)) for name in SCENARIOS}
    DIGESTS.write_text(json.dumps(digests, indent=2) + "\n")
    print(f"wrote {DIGESTS}")


if __name__ == "__main__":
    if sys.argv[1:] != ["record"]:
        sys.exit("usage: python3 -m tests.golden.arm_logs record")
    record()
