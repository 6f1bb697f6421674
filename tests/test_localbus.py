"""The in-process bus ``local`` (hil_sim/runtime/localbus.py): python-can's BusABC with the
virtual bus's behaviour (frames to every other bus on the channel, own frames only if asked,
channels apart, each receiver its own copy) without its per-receiver deep copies, the
receivers' acceptance filters applied when a frame is sent, blocking reads woken by a send
or a shutdown, and registered as a python-can interface."""

from __future__ import annotations

import threading
import time

import can
import pytest

from hil_sim.runtime.localbus import LocalBus

FRAMES = [
    can.Message(arbitration_id=0x101, data=[1, 2, 3], is_extended_id=False),
    can.Message(arbitration_id=0x18DAF110, data=[9] * 8, is_extended_id=True),
    can.Message(arbitration_id=0x202, is_remote_frame=True, dlc=4, is_extended_id=False),
    can.Message(arbitration_id=0x303, data=list(range(12)), is_fd=True, bitrate_switch=True,
                is_extended_id=False),
]


def _drain(bus: can.BusABC) -> list[can.Message]:
    out = []
    while (msg := bus.recv(timeout=0.0)) is not None:
        out.append(msg)
    return out


def _fields(msg: can.Message) -> tuple:
    return (msg.arbitration_id, msg.is_extended_id, msg.is_remote_frame, msg.is_fd,
            msg.bitrate_switch, msg.dlc, bytes(msg.data), msg.is_rx, msg.channel)


@pytest.fixture
def buses(request: pytest.FixtureRequest):
    opened: list[can.BusABC] = []

    def bus(interface: str, channel: str, **kwargs) -> can.BusABC:
        b = can.Bus(interface=interface, channel=f"{request.node.name}-{channel}", **kwargs)
        opened.append(b)
        return b

    yield bus
    for b in opened:
        b.shutdown()


def test_a_local_channel_delivers_what_a_virtual_one_does(buses) -> None:
    seen = {}
    for interface in ("virtual", "local"):
        tx, rx, own = (buses(interface, "ch"), buses(interface, "ch"),
                       buses(interface, "ch", receive_own_messages=True))
        other = buses(interface, "other")
        for msg in FRAMES:
            tx.send(msg)
        own.send(FRAMES[0])
        got = _drain(rx)
        assert all(m.channel.endswith("-ch") for m in got)
        seen[interface] = [[_fields(m)[:-1] for m in _drain(b)] for b in (own, other, tx)]
        seen[interface].insert(0, [_fields(m)[:-1] for m in got])
    assert seen["local"] == seen["virtual"]
    to_rx, to_own, to_other, to_tx = seen["local"]
    assert len(to_rx) == 5 and len(to_own) == 5 and to_own[-1][7] is False  # its own: not rx
    assert to_other == [] and len(to_tx) == 1  # tx hears own's frame, not its own


def test_each_receiver_gets_its_own_copy_stamped_at_the_send() -> None:
    tx, a, b = LocalBus("copies"), LocalBus("copies"), LocalBus("copies")
    try:
        sent = can.Message(arbitration_id=0x10, data=[1, 2], timestamp=5.0)
        before = time.time()
        tx.send(sent)
        ma, mb = a.recv(0.0), b.recv(0.0)
        assert ma is not mb and ma is not sent
        ma.data[0] = 99
        ma.timestamp = 0.0  # the bus logger re-stamps its copy
        assert mb.data[0] == 1 and mb.timestamp >= before and sent.data[0] == 1
        keep = LocalBus("copies", preserve_timestamps=True)
        keep.send(sent)
        assert a.recv(0.0).timestamp == 5.0
        keep.shutdown()
    finally:
        for bus in (tx, a, b):
            bus.shutdown()


def test_acceptance_filters_drop_frames_at_the_send_and_follow_set_filters() -> None:
    tx = LocalBus("filters")
    rx = LocalBus("filters", can_filters=[{"can_id": 0x100, "can_mask": 0x7F0,
                                           "extended": False}])
    try:
        for can_id, ext in ((0x105, False), (0x205, False), (0x105, True)):
            tx.send(can.Message(arbitration_id=can_id, is_extended_id=ext))
        assert [(m.arbitration_id, m.is_extended_id) for m in _drain(rx)] == [(0x105, False)]
        assert len(rx._mailbox) == 0  # the rejected ones never reached the mailbox
        rx.set_filters([{"can_id": 0x205, "can_mask": 0x7FF}])
        tx.send(can.Message(arbitration_id=0x105, is_extended_id=False))
        tx.send(can.Message(arbitration_id=0x205, is_extended_id=False))
        assert [m.arbitration_id for m in _drain(rx)] == [0x205]
        late = LocalBus("filters")  # a bus that joins gets the frames sent after it
        tx.send(can.Message(arbitration_id=0x105, is_extended_id=False))
        assert [m.arbitration_id for m in _drain(late)] == [0x105]
        late.shutdown()
    finally:
        tx.shutdown()
        rx.shutdown()


def test_a_blocking_read_wakes_at_a_send_times_out_and_ends_at_shutdown() -> None:
    tx, rx = LocalBus("block"), LocalBus("block")
    try:
        t0 = time.monotonic()
        assert rx.recv(timeout=0.05) is None and time.monotonic() - t0 >= 0.045
        got: list[can.Message | None] = []
        reader = threading.Thread(target=lambda: got.append(rx.recv(timeout=5.0)))
        reader.start()
        time.sleep(0.05)
        tx.send(can.Message(arbitration_id=0x7))
        reader.join(2.0)
        assert not reader.is_alive() and got[0].arbitration_id == 0x7
        notified = can.Notifier(rx, [listener := can.BufferedReader()], timeout=0.1)
        tx.send(can.Message(arbitration_id=0x8))
        assert listener.get_message(2.0).arbitration_id == 0x8
        notified.stop()
        raised: list[BaseException] = []

        def wait_forever() -> None:
            try:
                rx.recv(timeout=None)
            except can.CanOperationError as exc:
                raised.append(exc)

        waiting = threading.Thread(target=wait_forever)
        waiting.start()
        time.sleep(0.05)
        rx.shutdown()  # a reader blocked on the bus learns that it closed
        waiting.join(2.0)
        assert not waiting.is_alive() and "closed bus" in str(raised[0])
        with pytest.raises(can.CanOperationError):
            rx.send(can.Message(arbitration_id=0x9))
    finally:
        tx.shutdown()
        rx.shutdown()
