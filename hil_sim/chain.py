"""The arm's chain lines and a power-on run of chain addressing (firmware/addressing.py).

:class:`ChainLines` models the two wires besides the bus that tell a module where it sits:
the strap input, high on the module in the base socket only, and the chain line from each
module's output to the next module's input (low until the module holds its address). Modules
are slots ``0..M-1`` (M >= 1); ``feed[m]`` is the slot whose chain output drives slot m's
chain input, or -1 (the base, or an unconnected input). :meth:`ChainLines.straight` is the
arm: slot p - 1 at chain position p = 1..N. A miswired chain (two inputs on one output) is a
``feed`` with a repeated entry.

:class:`PowerOnRun` powers N modules on at random times on one :class:`~hil_sim.simbus.SimBus`
(1 Mbit/s, arbitrated) with its fault injection (i.i.d. loss per receiver), each on its own
clock (power-on offset, crystal drift) with a 1 ms task running ``addr_step`` and the bus's
receive callback running ``addr_receive``; it reports where every module ended and when.
Every draw comes from ``random.Random(f"addressing/{seed}")`` (serials, power-on times,
drifts) and the fault plan's own seeded streams, so a seed gives one run. With ``c_core``
(``hil_sim.cfirmware.load()``) the modules run the C twin firmware/c/addressing.c on
int64_t states instead: the same seed gives the same run, frame for frame.

Units: ``*_s`` seconds of simulated global (bus) time, ``*_ms`` milliseconds; the modules'
``now_ms`` is their own clock in whole ms.
"""

from __future__ import annotations

import random
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import can

from firmware import addressing as fa
from firmware import frames
from hil_sim.clock import NS_PER_S, NodeClock, s_to_ns
from hil_sim.faults import FaultPlan, IidLoss
from hil_sim.scheduler import Scheduler
from hil_sim.simbus import SimBus

NS_PER_MS: int = 1_000_000
POWER_ON_SPREAD_S: float = 0.1  #: default window of the random power-on times [s]
DRIFT_PPM: float = 100.0  #: crystals within +- this [ppm]
TIMEOUT_S: float = 5.0  #: a run gives up when not every module is addressed by then [s]
SETTLE_S: float = 0.2  #: after the last module took its address, run on this long [s]
CHECK_EVERY_NS: int = 5 * NS_PER_MS  #: how often the run looks whether every module is held


class ChainLines:
    """Strap inputs and chain lines of M module slots (see module doc)."""

    def __init__(self, feed: Sequence[int], strap: Sequence[int]) -> None:
        """``feed[m]``: slot driving slot m's chain input (-1: none); ``strap[m]``: 0/1."""
        m = len(feed)
        if m < 1 or len(strap) != m:
            raise ValueError(f"feed and strap: one entry per slot (at least one), got "
                             f"{len(feed)} and {len(strap)}")
        for k, f in enumerate(feed):
            if not isinstance(f, int) or not -1 <= f < m or f == k:
                raise ValueError(f"feed[{k}]: must be -1 or another slot 0..{m - 1}, got {f!r}")
        for k, s in enumerate(strap):
            if s not in (0, 1):
                raise ValueError(f"strap[{k}]: must be 0 or 1, got {s!r}")
        self.feed: list[int] = list(feed)
        self.strap: list[int] = list(strap)
        self.out: list[int] = [0] * m  #: each slot's chain output level

    @classmethod
    def straight(cls, n: int) -> ChainLines:
        """An arm of ``n`` modules: slot p - 1 at position p, the base strapped."""
        if not isinstance(n, int) or not 1 <= n <= frames.MAX_MODULES:
            raise ValueError(f"n: must be an int in 1..{frames.MAX_MODULES}, got {n!r}")
        return cls([k - 1 for k in range(n)], [1] + [0] * (n - 1))

    def chain_in(self, slot: int) -> int:
        """Level of slot's chain input now (0 when unconnected)."""
        f = self.feed[slot]
        return self.out[f] if f >= 0 else 0

    def set_out(self, slot: int, level: int) -> None:
        """Drive slot's chain output (0/1)."""
        self.out[slot] = level


@dataclass(frozen=True)
class PowerOnResult:
    """Outcome of one :class:`PowerOnRun`. Per-slot lists are in slot order."""

    n: int
    seed: int
    loss: float
    addresses: tuple[int, ...]  #: address each slot holds at the end (0 = none)
    power_on_s: tuple[float, ...]  #: bus time of each slot's power-on [s]
    held_s: tuple[float | None, ...]  #: bus time each slot took its address [s]
    counts: dict[str, int]  #: the modules' counters (S_N_*), summed over all slots
    frames: int  #: frames completed on the bus

    @property
    def ok(self) -> bool:
        """Every slot ends at its chain position (slot p - 1 at address p)."""
        return list(self.addresses) == list(range(1, self.n + 1))

    @property
    def done_s(self) -> float | None:
        """Bus time by which every module held its address [s], from the first possible
        power-on (t = 0); None if one never did."""
        return None if None in self.held_s else max(t for t in self.held_s if t is not None)

    @property
    def after_last_power_on_s(self) -> float | None:
        """``done_s`` measured from the last module's power-on [s]."""
        done = self.done_s
        return None if done is None else done - max(self.power_on_s)


COUNT_NAMES: dict[str, int] = {
    "frame": fa.S_N_FRAME, "taken": fa.S_N_TAKEN, "not_enabled": fa.S_N_NOT_ENABLED,
    "collision": fa.S_N_COLLISION, "lost": fa.S_N_LOST, "claims": fa.S_N_CLAIMS,
    "grants": fa.S_N_GRANTS,
}


class PowerOnRun:
    """N modules powered on at random times, addressing themselves over the simulated bus."""

    def __init__(self, n: int, seed: int = 0, loss: float = 0.0, *,
                 spread_s: float = POWER_ON_SPREAD_S, chain: ChainLines | None = None,
                 serials: Sequence[int] | None = None,
                 power_on_s: Sequence[float] | None = None,
                 c_core: tuple[Any, Any] | None = None) -> None:
        """``n`` modules (slots), ``seed`` of every draw, ``loss``: i.i.d. frame loss
        probability per receiver; power-on times uniform in [0, ``spread_s``] unless given
        (``power_on_s`` [s] per slot); ``chain``: the wiring (default: the straight arm);
        ``serials``: one per slot (default: drawn, distinct); ``c_core``: (lib, ffi) of the
        C firmware, whose addressing the modules then run."""
        chain = chain if chain is not None else ChainLines.straight(n)
        if len(chain.feed) != n:
            raise ValueError(f"chain: has {len(chain.feed)} slots for n = {n} modules")
        if not (isinstance(spread_s, (int, float)) and spread_s >= 0):
            raise ValueError(f"spread_s: must be a number >= 0 [s], got {spread_s!r}")
        rng = random.Random(f"addressing/{seed}")
        drawn = rng.sample(range(1, frames.SERIAL_MAX + 1), n)
        serials = list(serials) if serials is not None else drawn
        if len(serials) != n or len(set(serials)) != n:
            raise ValueError(f"serials: one distinct serial per module, got {serials!r} for "
                             f"n = {n}")
        times = [rng.uniform(0.0, spread_s) for _ in range(n)]
        times = list(power_on_s) if power_on_s is not None else times
        if len(times) != n or any(not 0 <= t for t in times):
            raise ValueError(f"power_on_s: one time >= 0 s per module, got {times!r}")
        drifts = [rng.uniform(-DRIFT_PPM, DRIFT_PPM) for _ in range(n)]
        self.n = n
        self.seed = seed
        self.loss = loss
        self.chain = chain
        self.sched = Scheduler()
        faults = FaultPlan([IidLoss(p=loss, per_receiver=True)] if loss else [], seed=seed)
        self.bus = SimBus(self.sched, "arm", bitrate=1_000_000, faults=faults)
        self.c_core = c_core
        self.states: list[Any] = [self._new_state(serials[k], chain.strap[k]) for k in range(n)]
        self.power_on_s: list[float] = times
        self.held_ns: list[int | None] = [None] * n
        for k in range(n):
            self.sched.at(s_to_ns(times[k], "power_on_s"), self._power_on, k, drifts[k])

    def _new_state(self, serial: int, strap: int) -> Any:
        """A module's state: the Python's list, or the C's int64_t array."""
        if self.c_core is None:
            return fa.addr_state(serial, strap)
        lib, ffi = self.c_core
        st = ffi.new("int64_t[]", lib.ADDR_STATE_LEN)
        if lib.addr_init(st, serial, strap) != 0:
            raise ValueError(f"serial must be in 1..{frames.SERIAL_MAX} and strap 0 or 1, got "
                             f"serial={serial!r}, strap={strap!r}")
        return st

    def _firmware(self, st: Any) -> tuple[Callable[[int, int, bytes, int, int], int],
                                          Callable[[int, int], tuple[int, bytes]]]:
        """(receive(can_id, dlc, data, now_ms, chain_in), step(now_ms, chain_in) -> (CAN ID,
        data) of the frame to send, ID 0: none) of one module's state."""
        if self.c_core is None:
            buf = bytearray(fa.LENGTH)

            def py_receive(can_id: int, dlc: int, data: bytes, now_ms: int, chain_in: int) -> int:
                return fa.addr_receive(st, can_id, dlc, data, now_ms, chain_in)

            def py_step(now_ms: int, chain_in: int) -> tuple[int, bytes]:
                return fa.addr_step(st, now_ms, chain_in, buf), bytes(buf)

            return py_receive, py_step
        lib, ffi = self.c_core
        cbuf = ffi.new("uint8_t[]", fa.LENGTH)

        def c_receive(can_id: int, dlc: int, data: bytes, now_ms: int, chain_in: int) -> int:
            return int(lib.addr_receive(st, can_id, dlc, data, len(data), now_ms, chain_in))

        def c_step(now_ms: int, chain_in: int) -> tuple[int, bytes]:
            return int(lib.addr_step(st, now_ms, chain_in, cbuf)), bytes(ffi.buffer(cbuf))

        return c_receive, c_step

    def _power_on(self, k: int, drift_ppm: float) -> None:
        clock = NodeClock(offset_s=self.sched.now / NS_PER_S, drift_ppm=drift_ppm, seed=k)
        node = self.sched.add_node(f"module{k}", clock)
        st = self.states[k]
        chain = self.chain
        receive, do_step = self._firmware(st)

        def on_frame(msg: can.Message) -> None:
            receive(msg.arbitration_id, msg.dlc, bytes(msg.data), node.local_ns() // NS_PER_MS,
                    chain.chain_in(k))
            self._note(k)

        port = self.bus.attach(node, rx_callback=on_frame)

        def step() -> None:
            cid, data = do_step(node.local_ns() // NS_PER_MS, chain.chain_in(k))
            chain.set_out(k, int(st[fa.S_CHAIN_OUT]))
            if cid:
                port.send(can.Message(arbitration_id=cid, data=data, is_extended_id=False))
            self._note(k)

        self.sched.every(fa.STEP_MS * NS_PER_MS, step, node=node)

    def _note(self, k: int) -> None:
        if self.held_ns[k] is None and self.states[k][fa.S_PHASE] == fa.PH_HELD:
            self.held_ns[k] = self.sched.now

    def run(self, timeout_s: float = TIMEOUT_S, settle_s: float = SETTLE_S) -> PowerOnResult:
        """Run until every module holds an address (or ``timeout_s`` of bus time), then
        ``settle_s`` more, and shut the bus down; the result is the state at the end."""
        end = s_to_ns(timeout_s, "timeout_s")
        while self.sched.now < end and None in self.held_ns:
            self.sched.run_for(CHECK_EVERY_NS)
        self.sched.run_for(s_to_ns(settle_s, "settle_s"))
        self.bus.shutdown()
        return self.result()

    def result(self) -> PowerOnResult:
        """Where every module is now."""
        counts = {name: sum(int(st[index]) for st in self.states)
                  for name, index in COUNT_NAMES.items()}
        return PowerOnResult(
            self.n, self.seed, self.loss,
            tuple(int(st[fa.S_ADDRESS]) if st[fa.S_PHASE] == fa.PH_HELD else 0
                  for st in self.states),
            tuple(self.power_on_s),
            tuple(None if t is None else t / NS_PER_S for t in self.held_ns),
            counts, self.bus.frames)
