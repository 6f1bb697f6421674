"""The one-thread executor of the ``virtual`` launch (hil_sim/runtime/cooperative.py): tasks of
several parts on their deadlines, a frame sent by one part's task handed to the other part
before the next task starts, parts added and removed while it runs."""

from __future__ import annotations

import threading
import time
import uuid

import can
import pytest

from hil_sim.runtime.cooperative import Cooperative
from hil_sim.runtime.deadline import Periodic
from hil_sim.runtime.part import Part
from hil_sim.runtime.pump import RxSource
from hil_sim.runtime.timebase import TimeBase

MS = 1_000_000


class Talker(Part):
    """Sends frame ID 0x10 + k at its k-th run, every 2 ms."""

    def __init__(self, channel: str, timebase: TimeBase) -> None:
        self.timebase = timebase
        self.bus = can.Bus(interface="virtual", channel=channel)
        self.buses = [self.bus]
        self.sources = [RxSource(self.bus, None)]
        self.sent: list[int] = []
        self.tasks = {"talk": Periodic("talk", 2 * MS, self._talk)}

    def _talk(self, now_ns: int) -> None:
        self.sent.append(now_ns)
        self.bus.send(can.Message(arbitration_id=0x10 + len(self.sent) % 0x100,
                                  data=bytes(2), is_extended_id=False))

    def handle(self, tag: str, msg: can.Message) -> None:  # pragma: no cover - tag None
        raise AssertionError("the talker reads nothing")


class Listener(Part):
    """Records every frame's arrival; a 1 ms task counts how many frames it saw at each run."""

    def __init__(self, channel: str, timebase: TimeBase) -> None:
        self.timebase = timebase
        self.bus = can.Bus(interface="virtual", channel=channel)
        self.buses = [self.bus]
        self.sources = [RxSource(self.bus, "arm")]
        self.arrivals: list[int] = []
        self.seen_at_tick: list[tuple[int, int]] = []  # (tick start [ns], frames so far)
        self.tasks = {"tick": Periodic("tick", 1 * MS, self._tick, phase_ns=MS // 2)}

    def _tick(self, now_ns: int) -> None:
        self.seen_at_tick.append((now_ns, len(self.arrivals)))

    def handle(self, tag: str, msg: can.Message) -> None:
        assert tag == "arm"
        self.arrivals.append(self.timebase.now_ns())


def _pair() -> tuple[str, TimeBase, Talker, Listener, Cooperative]:
    """A talker and a listener on a fresh virtual channel, both added to one executor."""
    channel = f"coop-{uuid.uuid4().hex}"
    tb = TimeBase()
    talker, listener = Talker(channel, tb), Listener(channel, tb)
    ex = Cooperative(tb)
    ex.add("talker", talker)
    ex.add("listener", listener)
    return channel, tb, talker, listener, ex


def _run(executor: Cooperative, seconds: float) -> None:
    stop = threading.Event()
    executor.run(stop, executor.timebase.now_ns() + int(seconds * 1e9))


def test_frames_reach_the_other_part_at_once_in_one_thread() -> None:
    _, _, talker, listener, ex = _pair()
    _run(ex, 0.3)
    assert len(talker.sent) > 100  # ~150 runs of a 2 ms task in 0.3 s
    assert len(listener.arrivals) == len(talker.sent)  # nothing lost, nothing duplicated
    delays = sorted(a - s for a, s in zip(listener.arrivals, talker.sent, strict=True))
    assert delays[len(delays) // 2] < 0.2 * MS, delays  # handed over right after the task
    # at every tick the listener already had every frame the talker sent before it
    for tick_ns, seen in listener.seen_at_tick:
        assert seen == sum(1 for t in talker.sent if t < tick_ns), (tick_ns, seen)
    assert ex.frames == len(listener.arrivals) and ex.cpu_s > 0
    for part in (talker, listener):
        part.close()


def test_parts_can_leave_and_join_while_it_runs() -> None:
    channel, tb, talker, listener, ex = _pair()
    stop = threading.Event()
    thread = threading.Thread(target=ex.run, args=(stop,))
    thread.start()
    time.sleep(0.1)
    closed: list[Part] = []
    assert ex.remove("listener", then=closed.append).wait(1.0)
    count = len(listener.arrivals)
    time.sleep(0.1)
    assert closed == [listener] and len(listener.arrivals) == count  # gone: no more frames
    before = len(talker.sent)
    again = Listener(channel, tb)  # its bus queues frames from here on
    assert ex.add("listener", again).wait(1.0)
    joined = len(talker.sent)
    time.sleep(0.1)
    stop.set()
    thread.join(timeout=2.0)
    assert not thread.is_alive()
    sent = len(talker.sent)
    assert sent - joined > 5 and again.seen_at_tick  # both ran after the join
    assert sent - joined <= len(again.arrivals) <= sent - before  # every frame since the join
    for part in (talker, listener, again):
        part.close()


def test_bad_idle_time_is_refused() -> None:
    with pytest.raises(ValueError, match="idle_s"):
        Cooperative(TimeBase(), idle_s=0.0)


def test_a_part_alone_stops_at_once_when_told_while_it_waits() -> None:
    """A part running alone (its own thread) waits up to 2 s for its next deadline; setting
    its stop event ends the run within a fraction of that, and frames received before are
    handled."""
    channel = f"alone-{uuid.uuid4().hex}"
    tb = TimeBase()
    listener = Listener(channel, tb)
    listener.tasks = {"tick": Periodic("tick", 2000 * MS, listener._tick, phase_ns=2000 * MS)}
    sender = can.Bus(interface="virtual", channel=channel)
    stop = threading.Event()
    thread = threading.Thread(target=listener.run, args=(stop,))
    thread.start()
    time.sleep(0.2)
    sender.send(can.Message(arbitration_id=0x21, data=bytes(1), is_extended_id=False))
    time.sleep(0.2)
    t0 = time.monotonic()
    stop.set()
    thread.join(timeout=5.0)
    stopped_after = time.monotonic() - t0
    sender.shutdown()
    listener.close()
    assert not thread.is_alive() and stopped_after < 0.5, stopped_after
    assert len(listener.arrivals) == 1 and listener.seen_at_tick == []
