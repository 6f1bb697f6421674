"""The arm bus's one-call delivery to the C firmware (hil_sim/arm_fanout.py,
hil_sim/c/arm_fanout.c): the bus routes, counts and orders the frame as before, the C reads
each module's clock as hil_sim/clock.py does (hil_sim/c/node_clock.c), and a closed loop with
the fan-out puts the same frames on the arm bus and ends with the same node counters as one
through the callbacks."""

from __future__ import annotations

import random

import can
import pytest

from hil_sim.clock import NodeClock
from hil_sim.closed_loop import ClosedLoop, LoopConfig
from hil_sim.faults import IidLoss
from hil_sim.scheduler import Scheduler
from hil_sim.simbus import SimBus

MS = 1_000_000


def test_the_c_reads_a_node_clock_as_the_python_does(core):
    lib, _ = core
    rng = random.Random(7)
    clocks = [NodeClock(offset_s=0.0015, drift_ppm=50.0), NodeClock(drift_ppm=-99_999.0),
              NodeClock(offset_s=-3.0, drift_ppm=99_999.0)]
    clocks += [NodeClock(offset_s=rng.uniform(-2.0, 2.0), drift_ppm=rng.uniform(-500, 500))
               for _ in range(40)]
    times = [0, 1, 999, 1_000_000, 3 * 10**9 + 7, 10**14, 2**62] + \
        [rng.randrange(0, 10**13) for _ in range(50)]
    for clock in clocks:
        for now in times:
            expected = clock.to_local(now)
            assert lib.node_clock_local_ns(now, clock.offset_ns, clock.drift_ppb) == expected, \
                (clock, now)
            assert lib.node_clock_us(now, clock.offset_ns, clock.drift_ppb) == \
                (expected // 1000) & 0xFFFFFFFF, (clock, now)


class _Recorder:
    """A receive group that records its flushes in the order of every delivery."""

    def __init__(self, order: list[str], names: list[str]) -> None:
        self.pending = [0] * len(names)
        self.order = order
        self.names = names

    def flush(self, m: can.Message) -> None:
        for k, marked in enumerate(self.pending):
            if marked:
                self.order.append(self.names[k])
                self.pending[k] = 0


def test_a_group_is_flushed_in_port_order_around_other_receivers():
    sched = Scheduler()
    bus = SimBus(sched, "arm", arbitration=False)
    order: list[str] = []
    sender = bus.attach("TX")
    a = bus.attach("A", rx_callback=lambda m: order.append("A"))
    bus.attach("B", rx_callback=lambda m: order.append("B"))
    c = bus.attach("C", rx_callback=lambda m: order.append("C"))
    down = bus.attach(sched.add_node("D"), rx_callback=lambda m: order.append("D"))
    group = _Recorder(order, ["A", "C", "D"])
    for member, port in enumerate((a, c, down)):
        port.join_rx_group(group, member)
    sched.node("D").set_down()
    sender.send(can.Message(arbitration_id=0x123, data=b"\x01", is_extended_id=False))
    sched.run_until(MS)
    assert order == ["A", "B", "C"]  # the group's members in place, a powered-off one skipped
    stats = bus.stats().nodes
    assert stats["A"]["rx_frames"] == stats["C"]["rx_frames"] == 1
    assert stats["D"]["rx_frames"] == 0


def _run(cfg: LoopConfig, direct: bool, restart_at_ms: int | None = None) -> dict:
    log: list[tuple[float, int, bytes]] = []
    loop = ClosedLoop(cfg, tap=lambda m: log.append((m.timestamp, m.arbitration_id,
                                                     bytes(m.data))), direct_hil=direct)
    assert (loop.arm_fanout is not None) == direct
    if restart_at_ms is not None:  # module 2's firmware reboots (fresh RAM): a new C node
        loop.sched.at(restart_at_ms * MS, loop.slots[1].restart)
    result = loop.run()
    return {"arm": log, "arm_stats": loop.arm.stats().to_dict(),
            "node_rx": [(s.firmware.arm_rx.counts, s.firmware.arm_rx.accepted,
                         s.firmware.arm_rx.lost, s.firmware.arm_rx.rejected(),
                         s.firmware.agent.q_cmd, s.firmware.state) for s in loop.slots],
            "error": result.final_error}


@pytest.mark.parametrize(("faults", "restart"), [([], None), ([], 350),
                                                 ([IidLoss(p=0.2, channel="arm")], None)],
                         ids=["steady", "module-2-reboots", "arm-loss"])
def test_the_fan_out_gives_what_the_callbacks_give(core, faults, restart):
    cfg = LoopConfig(modules=4, duration_s=0.6, firmware="c", plant_kernel="c", seed=5,
                     faults=faults)
    callbacks, fanned = _run(cfg, False, restart), _run(cfg, True, restart)
    assert len(fanned["arm"]) > 200
    assert sum(rx[1] for rx in fanned["node_rx"]) > 500  # frames the modules accepted
    for key in callbacks:
        assert fanned[key] == callbacks[key], key


def test_the_python_firmware_has_no_fan_out():
    assert ClosedLoop(LoopConfig(modules=2, duration_s=0.1)).arm_fanout is None
