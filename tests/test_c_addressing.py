"""The C chain addressing (firmware/c/addressing.c) against the Python firmware
(firmware/addressing.py): every constant of addressing.h equals the Python's; addr_init,
addr_receive and addr_step bit for bit (return value, the whole state, the frame packed) on
long random streams of steps and frames (claims and grants around the module's own serial
and address, in and out of range, corrupted, wrong DLC, short buffers, other IDs; chain input
toggling; time jumping), for base and chain modules; and whole power-on runs of 2..32 modules
with 10 % loss give the same result with the C as with the Python, frame for frame
(hil_sim/chain.py); and the same checksum as the Python over the stream of
tests/c/sanitize_addressing.c run under AddressSanitizer and UBSan. SOFTARM_C_SAMPLES sets
the lengths of the streams (at least and by default 10^4 operations per module kind, and
rounds of the driver). Where the C firmware cannot be built the tests skip with the reason;
under CI=true they fail instead."""

from __future__ import annotations

import os
import random
from pathlib import Path
from typing import Any

import c_checks
import pytest
from c_checks import run_driver

from firmware import addressing as fa
from firmware import e2e, frames
from hil_sim.chain import PowerOnRun

#: operations per random stream (at least 10^4: the stream must reach every path it checks)
SAMPLES = max(10_000, int(os.environ.get("SOFTARM_C_SAMPLES", "10000")))
#: the counters of rejections and losses
COUNTERS = (fa.S_N_FRAME, fa.S_N_TAKEN, fa.S_N_NOT_ENABLED, fa.S_N_COLLISION, fa.S_N_LOST)
#: C names whose Python constant is not ADDR_<name> of firmware/addressing.py
C_ALIASES = {"ADDR_ID_GRANT": frames.ID_ADDR_GRANT, "ADDR_ID_CLAIM": frames.ID_ADDR_CLAIM,
             "ADDR_KIND_GRANT": frames.KIND_ADDR_GRANT, "ADDR_KIND_CLAIM": frames.KIND_ADDR_CLAIM,
             "ADDR_SERIAL_BITS": frames.SERIAL_BITS}


def _python_value(name: str) -> int:
    if name in C_ALIASES:
        return C_ALIASES[name]
    if hasattr(fa, name):
        return getattr(fa, name)
    return getattr(fa, name.removeprefix("ADDR_"))


def test_every_constant_equals_the_pythons(core) -> None:
    lib, _ = core
    names = [n for n in dir(lib) if n.startswith("ADDR_")]
    assert {n: getattr(lib, n) for n in names} == {n: _python_value(n) for n in names}
    python = [n for n in dir(fa) if n.split("_")[0] in ("S", "PH", "REJ")]
    assert all(hasattr(lib, f"ADDR_{n}") for n in python)
    assert len(names) == 61 and lib.ADDR_STATE_LEN == len(fa.addr_state(1, 0))


def test_init_rejects_what_the_python_rejects(core) -> None:
    lib, ffi = core
    for serial, strap in ((0, 0), (1, 0), (frames.SERIAL_MAX, 1), (frames.SERIAL_MAX + 1, 0),
                          (-5, 0), (7, 2), (7, -1)):
        st = ffi.new("int64_t[]", fa.ADDR_STATE_LEN)
        py = [0] * fa.ADDR_STATE_LEN
        assert lib.addr_init(st, serial, strap) == fa.addr_init(py, serial, strap)
        assert list(st) == py


class _Pair:
    """One module's state on both sides, driven by the same random operations."""

    def __init__(self, core: tuple[Any, Any], serial: int, strap: int) -> None:
        self.lib, self.ffi = core
        self.py = fa.addr_state(serial, strap)
        self.c = self.ffi.new("int64_t[]", fa.ADDR_STATE_LEN)
        assert self.lib.addr_init(self.c, serial, strap) == 0
        self.py_buf = bytearray(8)
        self.c_buf = self.ffi.new("uint8_t[]", 8)

    def step(self, now_ms: int, chain_in: int) -> int:
        a = fa.addr_step(self.py, now_ms, chain_in, self.py_buf)
        b = self.lib.addr_step(self.c, now_ms, chain_in, self.c_buf)
        assert a == b
        if a:
            assert bytes(self.py_buf) == bytes(self.ffi.buffer(self.c_buf))
        assert list(self.c) == self.py
        return a

    def receive(self, can_id: int, dlc: int, data: bytes, now_ms: int, chain_in: int) -> int:
        a = fa.addr_receive(self.py, can_id, dlc, data, now_ms, chain_in)
        b = self.lib.addr_receive(self.c, can_id, dlc, data, len(data), now_ms, chain_in)
        assert a == b
        assert list(self.c) == self.py
        return a


def _frame(r: random.Random, pair: _Pair) -> tuple[int, int, bytes]:
    """A random addressing frame (or another one) near what this module would act on."""
    st = pair.py
    own = st[fa.S_SERIAL]
    serial = r.choice((own, own, 0, 1, frames.SERIAL_MAX, max(1, own - 1),
                       min(own + 1, frames.SERIAL_MAX), r.randrange(frames.SERIAL_MAX + 1)))
    base = st[fa.S_ADDRESS] or st[fa.S_OFFER] or 1
    address = r.choice((base, base, base + 1, base + 1, base + 2, base - 1, 0, 64, 65,
                        r.randrange(128)))
    can_id = r.choice((frames.ID_ADDR_CLAIM, frames.ID_ADDR_GRANT, frames.ID_ADDR_GRANT,
                       0x101, 0x032))
    verdict = r.choice((0, 1, 1, 2, 2, 3))
    reason = r.choice((0, 0, 1, 2, 3, r.randrange(8)))
    if st[fa.S_PHASE] == fa.PH_WAIT and r.random() < 0.1:  # an invitation
        can_id, serial, verdict, reason = frames.ID_ADDR_GRANT, 0, frames.ADDR_OPEN, 0
    if st[fa.S_PHASE] == fa.PH_CLAIM and r.random() < 0.1:  # the answer to its claim
        can_id, serial, address = frames.ID_ADDR_GRANT, own, st[fa.S_OFFER]
    if st[fa.S_PHASE] == fa.PH_HELD and r.random() < 0.6:  # claims for the next addresses
        can_id, address = frames.ID_ADDR_CLAIM, base + r.choice((1, 1, 2, 3))
        serial = r.choice((1, 2, max(1, own - 1), r.randrange(1, frames.SERIAL_MAX + 1)))
    if verdict == 0 and r.random() < 0.7:
        serial, reason = 0, 0
    elif verdict == 1 and r.random() < 0.7:
        reason = 0
    word = ((serial << frames.ADDR_SERIAL_BIT) | ((address & 0x7F) << frames.ADDR_ADDRESS_BIT)
            | (verdict << frames.ADDR_VERDICT_BIT) | (reason << frames.ADDR_REASON_BIT)
            | (r.randrange(1024) << 54 if r.random() < 0.1 else 0))
    buf = bytearray(word.to_bytes(8, "little"))
    e2e.protect(buf, 8, can_id if r.random() < 0.97 else can_id ^ 1, r.choice(range(16)))
    dlc = 8
    u = r.random()
    if u < 0.03:
        buf[r.randrange(8)] ^= 1 << r.randrange(8)
    elif u < 0.05:
        dlc = r.choice((0, 7, 9, 15))
    elif u < 0.06:
        return can_id, 8, bytes(buf[:r.randrange(8)])
    return can_id, dlc, bytes(buf)


@pytest.mark.parametrize("strap", [0, 1])
@pytest.mark.parametrize("serial", [1, 0x15A5A5A5, frames.SERIAL_MAX])
def test_random_streams_are_bit_exact(core, strap: int, serial: int) -> None:
    r = random.Random(f"c_addressing/{strap}/{serial}")
    pair = _Pair(core, serial, strap)
    now = r.randrange(1 << 40)
    chain_in = 0
    phases = set()
    sent = set()
    grew: set[int] = set()
    for _ in range(SAMPLES):
        before = list(pair.py)
        u = r.random()
        if u < 0.02:
            chain_in ^= 1
        if u < 0.4:
            now += r.choice((0, 1, 1, 1, 2, 19, 20, 21, 199, 200, 5000))
            sent.add(pair.step(now, chain_in))
        else:
            can_id, dlc, data = _frame(r, pair)
            pair.receive(can_id, dlc, data, now, chain_in)
        phases.add(pair.py[fa.S_PHASE])
        grew |= {k for k in COUNTERS if pair.py[k] > before[k]}
        if r.random() < 0.01:  # a restart
            fa.addr_init(pair.py, serial, strap)
            pair.lib.addr_init(pair.c, serial, strap)
    # the stream reached every phase this kind of module can be in
    assert phases == ({fa.PH_WAIT, fa.PH_CLAIM, fa.PH_HELD, fa.PH_FAULT} if strap else
                      {fa.PH_WAIT, fa.PH_CLAIM, fa.PH_HELD})
    assert sent == {0, frames.ID_ADDR_CLAIM, frames.ID_ADDR_GRANT}
    assert grew == set(COUNTERS)  # every rejection path was taken


@pytest.mark.parametrize(("n", "seed"), [(2, 0), (5, 1), (17, 2), (32, 3)])
def test_power_on_runs_are_the_pythons(core, n: int, seed: int) -> None:
    py = PowerOnRun(n, seed=seed, loss=0.1).run()
    c = PowerOnRun(n, seed=seed, loss=0.1, c_core=core).run()
    assert py.ok and c == py


# --- the sanitizer driver's stream ------------------------------------------------------------

#: the driver's modules: serials and straps (tests/c/sanitize_addressing.c)
DRIVER_MODULES = ((1, 1), (0x15A5A5A5, 0), (frames.SERIAL_MAX, 0), (77, 1))


def stream_checksum(rounds: int) -> int:
    """The checksum of tests/c/sanitize_addressing.c computed with the Python firmware, the
    driver's draws in its order."""
    g = c_checks.Stream()
    total = 0
    states = [fa.addr_state(serial, strap) for serial, strap in DRIVER_MODULES]
    now = [0] * len(states)
    chain = [0] * len(states)
    buf = bytearray(8)
    for _ in range(rounds):
        m = g.u64() % 4
        st = states[m]
        now[m] += g.u64() % 25
        if g.u64() % 32 == 0:
            chain[m] ^= 1
        if g.u64() % 5 < 2:
            ret = fa.addr_step(st, now[m], chain[m], buf)
            total += ret + (sum(buf) if ret else 0)
        else:
            pick = g.u64() % 4
            can_id = (frames.ID_ADDR_CLAIM if pick == 1 else 0x101 if pick == 3
                      else frames.ID_ADDR_GRANT)
            base = st[fa.S_ADDRESS] or st[fa.S_OFFER] or 1
            serial = st[fa.S_SERIAL] if g.u64() % 5 < 2 else g.u64() & frames.SERIAL_MAX
            address = base + g.u64() % 5 - 1
            verdict = g.u64() % 4
            reason = g.u64() % 8 if g.u64() % 4 == 0 else 0
            counter = g.u64() % 16
            if verdict == frames.ADDR_OPEN and g.u64() % 2 == 0:
                serial = 0
            word = ((serial << frames.ADDR_SERIAL_BIT)
                    | ((address & 0x7F) << frames.ADDR_ADDRESS_BIT)
                    | (verdict << frames.ADDR_VERDICT_BIT) | (reason << frames.ADDR_REASON_BIT))
            data = bytearray(word.to_bytes(8, "little"))
            e2e.protect(data, 8, can_id ^ 1 if g.u64() % 32 == 0 else can_id, counter)
            dlc = g.u64() % 16 if g.u64() % 32 == 0 else 8
            length = g.u64() % 9 if g.u64() % 64 == 0 else 8
            total += fa.addr_receive(st, can_id, dlc, bytes(data[:length]), now[m], chain[m])
        total += sum(st)
        if g.u64() % 1000 == 0:
            fa.addr_init(st, *DRIVER_MODULES[m])
    return total & c_checks.Stream.MASK


def test_the_stream_runs_clean_under_the_sanitizers_with_the_python_checksum(tmp_path: Path
                                                                              ) -> None:
    out = run_driver("sanitize_addressing", tmp_path, str(SAMPLES))
    assert int(out) == stream_checksum(SAMPLES)
