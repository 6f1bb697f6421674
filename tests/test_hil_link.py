"""The closed loop's direct HIL link (hil_sim/hil_link.py, hil_sim/c/hil_link.c): with the C
firmware, sensor frames and pressure commands handed over in C give what the simulated bus
gives (arm-bus log, plant state, every node's receive counters, the HIL channel's counters),
and the link stays off wherever the bus could act on a frame."""

from __future__ import annotations

import numpy as np
import pytest

from hil_sim.closed_loop import ClosedLoop, LoopConfig
from hil_sim.faults import IidLoss, Latency, StuckSensor
from hil_sim.scheduler import Scheduler
from hil_sim.simbus import SimBus

MS = 1_000_000


def _run(cfg: LoopConfig, direct: bool, restart_at_ms: int | None = None) -> dict:
    """One run: what it put on the arm bus, the plant's end state and every counter."""
    log: list[tuple[float, int, bytes]] = []
    loop = ClosedLoop(cfg, tap=lambda m: log.append((m.timestamp, m.arbitration_id,
                                                     bytes(m.data))), direct_hil=direct)
    assert (loop.hil_link is not None) == direct
    if restart_at_ms is not None:  # module 2's firmware reboots (fresh RAM) mid-run
        loop.sched.at(restart_at_ms * MS, loop.slots[1].restart)
    result = loop.run()
    return {"arm": log, "q": loop.plant.q.tobytes(), "pressures": result.pressures_kpa.tobytes(),
            "hil": loop.hil.stats().to_dict(), "hil_per_id": dict(loop.hil.per_id),
            "node_rx": [(s.firmware.hil_rx.accepted, s.firmware.hil_rx.lost,
                         s.firmware.hil_rx.rejected(), s.firmware.sensor_rejected)
                        for s in loop.slots],
            "error": result.final_error}


@pytest.mark.parametrize("restart", [None, 350], ids=["steady", "module-2-reboots"])
def test_the_direct_link_gives_what_the_bus_gives(core, restart):
    cfg = LoopConfig(modules=3, duration_s=0.6, firmware="c", plant_kernel="c", seed=4)
    via_bus, direct = _run(cfg, False, restart), _run(cfg, True, restart)
    assert len(direct["arm"]) > 100
    assert direct["hil"]["frames"] > 3000  # 6 pose frames per ms, 3 commands, gravity
    for key in via_bus:
        assert direct[key] == via_bus[key], key


@pytest.mark.parametrize("faults", [[IidLoss(p=0.1, channel="hil")],
                                    [Latency(latency_s=1e-4, channel="hil")],
                                    [IidLoss(p=0.1, channel="arm")],
                                    [StuckSensor(start_s=0.1, end_s=0.2, module=1)]],
                         ids=["hil-loss", "hil-latency", "arm-loss", "stuck-sensor"])
def test_the_link_stays_off_where_a_fault_could_act(core, faults):
    loop = ClosedLoop(LoopConfig(modules=2, duration_s=0.1, firmware="c", faults=faults))
    assert loop.hil_link is None


def test_the_python_firmware_has_no_link():
    assert ClosedLoop(LoopConfig(modules=2, duration_s=0.1)).hil_link is None


def test_direct_receiver_is_the_one_typed_receiver_of_an_ideal_channel():
    sched = Scheduler()
    bus = SimBus(sched, "hil", arbitration=False)
    plant = bus.attach("PLANT", accept_ids=(0x101,), data_callback=lambda *a: None)
    m1 = bus.attach("M1", accept_ids=(0x201, 0x301), data_callback=lambda *a: None)
    bus.attach("M2", accept_ids=(0x301,), data_callback=lambda *a: None)
    bus.attach("LOG", accept_ids=(0x401,))  # takes can.Message objects only
    assert bus.direct_receiver(plant, 0x201) is m1
    assert bus.direct_receiver(m1, 0x101) is plant
    assert bus.direct_receiver(plant, 0x301) is None  # two receivers
    assert bus.direct_receiver(plant, 0x401) is None  # no data callback
    assert bus.direct_receiver(plant, 0x501) is None  # nobody
    bus.count_direct(plant, 0x201, m1, 3)
    stats = bus.stats().to_dict()
    assert stats["frames"] == 3 and bus.per_id == {0x201: 3}
    assert stats["nodes"]["PLANT"]["tx_frames"] == 3 and stats["nodes"]["M1"]["rx_frames"] == 3
    tapped = SimBus(Scheduler(), "hil", arbitration=False, tap=lambda m: None)
    a = tapped.attach("A", data_callback=lambda *a: None)
    b = tapped.attach("B", accept_ids=(0x201,), data_callback=lambda *a: None)
    assert tapped.direct_receiver(a, 0x201) is None and tapped.direct_receiver(b, 0x201) is None


def test_a_direct_run_reaches_the_target_as_the_bus_run(core):
    """A whole short run to the default target: the same final error to the bit."""
    cfg = LoopConfig(modules=3, duration_s=2.0, firmware="c", plant_kernel="c")
    errors = [_run(cfg, direct)["error"] for direct in (False, True)]
    assert np.isfinite(errors[0]) and errors[0] == errors[1]
