"""Bus-level co-simulation: the DBC's periodic traffic on the simulated bus (hil_sim.simbus),
logged through the bus logger, analysed by the report: measured load within 1 % of the static
expectation for the same configuration, measured worst latency never above the analysis bound.

Every sender queues all its frames at the same instants (phase 0: the critical instant of the
analysis), frames carry realistic E2E-protected payloads encoded with cantools, and each frame
is also logged at the moment it is queued (channel 1) so that the report can measure latency.
"""

from __future__ import annotations

import random
from pathlib import Path

import can
import cantools
import pytest

from firmware import e2e
from host.bus import dbc_spec, log_analysis, static_budget
from host.bus.log_reader import read_log
from host.bus.logger import BusLogger

simbus = pytest.importorskip("hil_sim.simbus")
scheduler = pytest.importorskip("hil_sim.scheduler")

REPO = Path(__file__).resolve().parents[1]
DBC = REPO / "dbc" / "softarm.dbc"
NS = 1_000_000_000


def _values(message: cantools.database.Message, rng: random.Random) -> dict[str, float]:
    """Plausible physical values: positions of a few cm to 0.3 m, small integers."""
    values: dict[str, float] = {}
    for sig in message.signals:
        lo = sig.minimum if sig.minimum is not None else 0.0
        hi = sig.maximum if sig.maximum is not None else 0.0
        if sig.choices:
            values[sig.name] = min(sig.choices)
        elif sig.scale != 1:
            values[sig.name] = max(lo, min(hi, rng.uniform(-0.3, 0.3)))
        else:
            values[sig.name] = int(max(lo, min(hi, rng.randrange(0, 4))))
    return values


def _run(tmp_path: Path, modules: int, bitrate: int, seconds: float) -> Path:
    db = cantools.database.load_file(str(DBC))
    spec = dbc_spec.load(DBC)
    sched = scheduler.Scheduler()
    log = tmp_path / f"cosim_{modules}_{bitrate}.log"
    logger = BusLogger(None, [log], quiet=True)
    bus = simbus.SimBus(sched, "arm", bitrate=bitrate, tap=logger.handle)
    rng = random.Random(modules * 7 + bitrate)
    ports: dict[str, object] = {}
    selected = {f.name for f in dbc_spec.select_flows(spec, modules)}
    for message in db.messages:
        if message.name not in selected:
            continue
        sender = message.senders[0]
        if sender not in ports:
            ports[sender] = bus.attach(sender)
        port = ports[sender]
        counter = [0]

        def send(message=message, port=port, counter=counter) -> None:
            data = bytearray(message.encode(_values(message, rng), strict=False))
            e2e.protect(data, len(data), message.frame_id, counter[0])
            counter[0] = e2e.next_counter(counter[0])
            msg = can.Message(
                arbitration_id=message.frame_id,
                data=bytes(data),
                is_extended_id=False,
                timestamp=sched.now_s,
            )
            queued = can.Message(
                arbitration_id=msg.arbitration_id,
                data=msg.data,
                is_extended_id=False,
                timestamp=sched.now_s,
                channel=1,
                is_rx=False,
            )
            logger.handle(queued)
            port.send(msg)

        sched.every(message.cycle_time * NS // 1000, send)
    sched.run_until(int(seconds * NS))
    logger.close()
    for port in ports.values():
        port.shutdown()
    return log


@pytest.mark.skipif(not DBC.exists(), reason="dbc/softarm.dbc not generated yet")
@pytest.mark.parametrize(("modules", "bitrate"), [(5, 1_000_000), (20, 500_000)])
def test_measured_load_and_latency_match_the_analysis(
    tmp_path: Path, modules: int, bitrate: int
) -> None:
    log = _run(tmp_path, modules, bitrate, seconds=3.0)
    spec = dbc_spec.load(DBC)
    report = log_analysis.analyse(
        read_log(log), spec, log_analysis.Options(bitrate=bitrate, tx_channel="1")
    )
    assert report["failed"] == []
    config = static_budget.Config(modules=modules, bitrate=bitrate)
    measured = report["load"]["measured_mean"]
    # static expectation of the configuration (DBC frames of N modules at their cycle times)
    # with each frame's mean wire time: equal within 1 % (the log spans 299 periods + a frame)
    seconds = {row["can_id"]: row["mean_duration_s"] for row in report["ids"]}
    static = static_budget.static_expected_load(spec, config, frame_seconds=seconds)
    assert measured == pytest.approx(static, rel=0.01)
    # the purely static model (random payload bits) is within 2 % for these payloads
    assert measured == pytest.approx(static_budget.static_expected_load(spec, config), rel=0.02)
    assert report["load"]["overlapping_frames"] == 0
    rows = report["ids"]
    assert len(rows) == len(dbc_spec.select_flows(spec, modules))
    assert report["latency"]["pairs"] == report["frames"]
    for row in rows:
        assert row["lost"] == row["gaps"] == row["crc_failures"] == 0
        assert 0 < row["latency_max_ms"] <= row["response_bound_ms"] + 1e-6
    # the bound is not vacuous: at the critical instant the lowest-priority frame waits for all
    # the others (the rest of the bound is the worst-case stuffing of every frame)
    lowest = rows[-1]
    assert lowest["latency_max_ms"] >= 0.6 * lowest["response_bound_ms"]
