"""The HIL channel's typed path (SimNodeBus.send_data): the frames, order and counts of
``send`` without a can.Message, and ``send``'s path wherever a fault, latency, tap or echo
can act on the frame."""

from __future__ import annotations

import can
import pytest

from hil_sim.faults import FaultPlan, IidLoss
from hil_sim.scheduler import Scheduler
from hil_sim.simbus import DataTxPort, SimBus

FRAMES = [(0x201, b"\x01\x02\x03"), (0x202, b"\xaa" * 8), (0x201, b""), (0x301, b"\x07")]


def _rig(typed: bool, **bus_args: object) -> tuple[Scheduler, SimBus, list, list]:
    """A plant port and two module ports (acceptance filters as the closed loop's); the
    modules record what they get as (receiver, id, dlc, data, time)."""
    sched = Scheduler()
    bus = SimBus(sched, "hil", arbitration=False, **bus_args)
    got: list[tuple[str, int, int, bytes, int]] = []
    ports = []
    for name, ids in (("M1", (0x201, 0x301)), ("M2", (0x202, 0x301))):
        def record(can_id: int, dlc: int, data: bytes, name: str = name) -> None:
            got.append((name, can_id, dlc, bytes(data), sched.now))

        if typed:
            ports.append(bus.attach(name, accept_ids=ids, data_callback=record))
        else:
            ports.append(bus.attach(name, accept_ids=ids, rx_callback=lambda m, r=record: r(
                m.arbitration_id, m.dlc, m.data)))
    plant = bus.attach("PLANT", accept_ids=(0x101,))
    return sched, bus, [plant, *ports], got


def _send_all(sched: Scheduler, plant, typed: bool) -> None:
    for k, (can_id, data) in enumerate(FRAMES):
        if typed:
            sched.at(1000 * k, plant.send_data, can_id, data)
        else:
            sched.at(1000 * k, plant.send, can.Message(arbitration_id=can_id,
                                                       is_extended_id=False, data=data))
    sched.run_until(1_000_000)


@pytest.mark.parametrize("bus_args", [{}, {"latency_s": 50e-6},
                                      {"faults": FaultPlan([IidLoss(p=0.5, channel="hil")],
                                                           seed=3)}],
                         ids=["ideal", "latency", "loss"])
def test_send_data_gives_what_send_gives(bus_args: dict) -> None:
    """Same receivers, order, times, payloads and counters as send, on the ideal channel and
    where latency or a loss fault make send_data take send's path."""
    results = []
    for typed in (False, True):
        sched, bus, ports, got = _rig(typed, **bus_args)
        _send_all(sched, ports[0], typed)
        results.append((got, bus.stats().to_dict()))
        for p in ports:
            p.shutdown()
    (got_send, stats_send), (got_typed, stats_typed) = results
    assert got_typed == got_send and stats_typed == stats_send
    if "faults" in bus_args:
        assert 0 < len(got_send) < 5  # the fault acted (5 deliveries without it)
    else:
        assert [g[:4] for g in got_send] == [("M1", 0x201, 3, b"\x01\x02\x03"),
                                             ("M2", 0x202, 8, b"\xaa" * 8), ("M1", 0x201, 0, b""),
                                             ("M1", 0x301, 1, b"\x07"), ("M2", 0x301, 1, b"\x07")]


def test_send_data_reaches_a_receiver_without_data_callback_as_a_message() -> None:
    sched = Scheduler()
    bus = SimBus(sched, "hil", arbitration=False)
    tx = bus.attach("PLANT")
    rx = bus.attach("M1")
    sched.at(2000, tx.send_data, 0x123, b"\x05\x06")
    sched.run_until(5000)
    (m,) = list(rx)
    assert (m.arbitration_id, bytes(m.data), m.dlc, m.is_extended_id) == (0x123, b"\x05\x06", 2,
                                                                           False)
    assert (m.channel, m.is_rx, round(m.timestamp * 1e9)) == ("hil", True, 2000)
    assert bus.stats().nodes["M1"]["rx_frames"] == 1
    tx.shutdown()
    rx.shutdown()


def test_send_data_of_a_node_that_is_down_is_dropped_and_a_shut_port_raises() -> None:
    sched = Scheduler()
    bus = SimBus(sched, "hil", arbitration=False)
    node = sched.add_node("M1")
    got: list[int] = []
    tx = bus.attach(node)
    bus.attach("PLANT", data_callback=lambda can_id, dlc, data: got.append(can_id))
    node.set_down()
    DataTxPort(tx).send(0x101, bytearray(b"\x01\x02\x03"), 2)
    assert got == [] and tx.stats.tx_dropped == 1
    node.set_up()
    DataTxPort(tx).send(0x101, bytearray(b"\x01\x02\x03"), 2)
    assert got == [0x101] and tx.stats.tx_frames == 1
    tx.shutdown()
    with pytest.raises(can.CanOperationError, match="shut down"):
        tx.send_data(0x101, b"")
