"""Chain addressing (firmware/addressing.py) from power-on on the simulated bus (hil_sim/chain.py):
every N = 2..32 ends at its chain position, 32 modules within 2 s of bus time with 10 % loss,
and forged, colliding and not-enabled claims are rejected and counted by the modules that hold
the chain; plus the frame checks, the frames' layout against the DBC, and no allocation."""

from __future__ import annotations

import tracemalloc
from pathlib import Path

import can
import cantools
import pytest

from firmware import addressing as fa
from firmware import e2e, frames
from firmware.codec import TxFrame
from hil_sim.chain import ChainLines, PowerOnResult, PowerOnRun

ROOT = Path(__file__).resolve().parents[1]
ARM = frames.arm_bus(frames.DEFAULT_MODULES)
GRANT = next(f for f in ARM.frames if f.can_id == frames.ID_ADDR_GRANT)
CLAIM = next(f for f in ARM.frames if f.can_id == frames.ID_ADDR_CLAIM)
BOUND_S = 2.0  #: issue 19: 32 modules addressed within 2 s of bus time
REJECTIONS = ("frame", "taken", "not_enabled", "collision", "lost")


def _raw_frame(can_id: int, serial: int, address: int, verdict: int = 0, reason: int = 0
               ) -> bytes:
    """A frame with these field values as they are, in range or not (bit positions of
    firmware/frames.py), counter 0 and a valid E2E CRC."""
    word = ((serial << frames.ADDR_SERIAL_BIT) | (address << frames.ADDR_ADDRESS_BIT)
            | (verdict << frames.ADDR_VERDICT_BIT) | (reason << frames.ADDR_REASON_BIT))
    buf = bytearray(word.to_bytes(8, "little"))
    e2e.protect(buf, 8, can_id, 0)
    return bytes(buf)


def _counter_15(data: bytes) -> bytes:
    buf = bytearray(data)
    e2e.protect(buf, 8, frames.ID_ADDR_CLAIM, 15)
    return bytes(buf)


def _claim_bytes(serial: int, address: int) -> bytes:
    """An AddrClaim packed from the frame definition (firmware/codec.py, not addressing.py)."""
    tx = TxFrame(CLAIM)
    tx.pack([0, 0, serial, address])
    return bytes(tx.buf)


def _grant_bytes(serial: int, address: int, verdict: int, reason: int) -> bytes:
    tx = TxFrame(GRANT)
    tx.pack([0, 0, serial, address, verdict, reason])
    return bytes(tx.buf)


class _Listener:
    """Every AddrGrant seen on a run's bus, decoded as (verdict, address, serial, reason)."""

    def __init__(self, run: PowerOnRun) -> None:
        self.grants: list[tuple[int, int, int, int]] = []
        self.db = cantools.database.load_file(str(ROOT / "dbc" / "softarm.dbc"), strict=True)
        run.bus.attach("listener", rx_callback=self._on)

    def _on(self, msg: can.Message) -> None:
        if msg.arbitration_id == frames.ID_ADDR_GRANT:
            d = self.db.decode_message(msg.arbitration_id, msg.data, decode_choices=False)
            self.grants.append((d["Verdict"], d["Address"], d["Serial"], d["Reason"]))

    def rejected(self, reason: int) -> list[tuple[int, int]]:
        """(address, serial) of every REJECTED with ``reason``."""
        return [(a, s) for v, a, s, r in self.grants if v == frames.ADDR_REJECTED and r == reason]


def _forge(run: PowerOnRun, at_s: float, data: bytes, can_id: int = frames.ID_ADDR_CLAIM) -> None:
    """A node that is no module sends one frame at bus time ``at_s``."""
    port = run.bus.attach(f"forger{at_s}")
    run.sched.at(round(at_s * 1e9), port.send,
                 can.Message(arbitration_id=can_id, data=data, is_extended_id=False))


@pytest.mark.parametrize("n", range(2, 33))
def test_every_module_ends_at_its_chain_position(n: int) -> None:
    r = PowerOnRun(n, seed=n).run()
    assert r.ok, r.addresses
    assert all(r.counts[k] == 0 for k in REJECTIONS), r.counts


def _lossy_runs() -> list[PowerOnResult]:
    return [PowerOnRun(32, seed=seed, loss=0.1).run() for seed in range(10)]


@pytest.fixture(scope="module")
def lossy() -> list[PowerOnResult]:
    """10 seeded power-ons of 32 modules, random start order, 10 % i.i.d. loss per receiver."""
    return _lossy_runs()


def test_ten_seeded_lossy_power_ons_all_succeed(lossy: list[PowerOnResult]) -> None:
    for r in lossy:
        assert r.ok, (r.seed, r.addresses)
        assert r.counts["frame"] == r.counts["taken"] == r.counts["not_enabled"] == 0
    orders = {tuple(sorted(range(32), key=lambda k: r.power_on_s[k])) for r in lossy}
    assert len(orders) == 10 and tuple(range(32)) not in orders  # random start orders
    # the loss acted: more claims than modules were needed
    assert all(r.counts["claims"] > 32 for r in lossy)


def test_thirty_two_modules_within_the_bound(lossy: list[PowerOnResult]) -> None:
    worst = max(r.done_s for r in lossy if r.done_s is not None)
    clean = PowerOnRun(32, seed=0).run().done_s
    print(f"\n32 modules, 10 % loss, 10 seeds: worst {worst:.3f} s of bus time from t = 0 "
          f"(power-on spread 0.1 s); without loss {clean:.3f} s")
    assert clean is not None and clean < worst <= BOUND_S


def test_a_seed_gives_one_run() -> None:
    a, b = (PowerOnRun(12, seed=7, loss=0.1).run() for _ in range(2))
    assert a == b and a.ok


def test_a_module_powered_on_late_is_invited_by_the_tip() -> None:
    """Module 3 comes 2.5 s after the others: the tip's invitations have slowed down to every
    INVITE_SLOW_MS by then, and the newcomer holds address 3 within one of those periods."""
    run = PowerOnRun(3, seed=9, power_on_s=[0.0, 0.01, 2.5])
    r = run.run()
    assert r.ok
    late = r.held_s[2]
    assert late is not None and 2.5 < late <= 2.5 + (fa.INVITE_SLOW_MS + 10) / 1000
    assert r.held_s[1] is not None and r.held_s[1] < 0.1


def test_a_claim_for_a_taken_address_is_rejected_by_its_holder() -> None:
    run = PowerOnRun(4, seed=3)
    seen = _Listener(run)
    _forge(run, 0.5, _claim_bytes(0x1234, 2))
    r = run.run(settle_s=0.6)
    assert r.ok
    holder = run.states[1]
    assert holder[fa.S_N_TAKEN] == 1 and r.counts["taken"] == 1
    assert seen.rejected(frames.ADDR_REASON_TAKEN) == [(2, 0x1234)]


def test_a_claim_whose_chain_line_is_not_enabled_is_rejected_by_the_chains_end() -> None:
    # only the base is on at first: its chain line enables address 2, not 3
    run = PowerOnRun(4, seed=4, power_on_s=[0.0, 0.3, 0.31, 0.32])
    seen = _Listener(run)
    _forge(run, 0.1, _claim_bytes(0xBEEF, 3))
    _forge(run, 0.8, _claim_bytes(0xCAFE, 7))  # after the power-on: beyond the chain's end
    r = run.run(settle_s=0.6)
    assert r.ok
    assert run.states[0][fa.S_N_NOT_ENABLED] == 1  # the base, the chain's end at 0.1 s
    assert run.states[3][fa.S_N_NOT_ENABLED] == 1  # module 4, the chain's end at 0.8 s
    assert r.counts["not_enabled"] == 2
    assert seen.rejected(frames.ADDR_REASON_NOT_ENABLED) == [(3, 0xBEEF), (7, 0xCAFE)]


def test_an_unconnected_chain_input_never_claims() -> None:
    chain = ChainLines([-1, 0, -1], [1, 0, 0])  # slot 2's chain input is not wired
    r = PowerOnRun(3, seed=5, chain=chain).run()
    assert r.addresses == (1, 2, 0)
    assert r.counts["claims"] == 2 + 1  # the base's two claims and slot 1's one


def test_colliding_claims_are_arbitrated_by_serial() -> None:
    # slots 1 and 2 both hang on the base's chain line (a miswired arm): both claim address 2
    chain = ChainLines([-1, 0, 0], [1, 0, 0])
    run = PowerOnRun(3, seed=6, chain=chain, serials=[900, 500, 100],
                     power_on_s=[0.0, 0.001, 0.002])
    seen = _Listener(run)
    r = run.run()
    assert r.addresses[2] == 2  # the lower serial wins address 2
    assert run.states[0][fa.S_N_COLLISION] == 1  # counted by the base, who arbitrated
    assert run.states[1][fa.S_N_LOST] == 1
    assert seen.rejected(frames.ADDR_REASON_COLLISION) == [(2, 500)]
    assert r.addresses[1] == 3  # the loser, still enabled, takes the next address
    assert sorted(r.addresses) == [1, 2, 3]


@pytest.mark.parametrize("serials", [(70, 60), (60, 70)])
def test_two_strapped_modules_the_lower_serial_keeps_address_one(serials: tuple[int, int]
                                                                 ) -> None:
    chain = ChainLines([-1, -1], [1, 1])  # a miswired arm: two modules in the base socket
    run = PowerOnRun(2, seed=8, chain=chain, serials=list(serials), power_on_s=[0.0, 0.0005])
    r = run.run()
    winner, loser = (1, 0) if serials[1] < serials[0] else (0, 1)
    assert r.addresses[winner] == 1 and r.addresses[loser] == 0
    assert run.states[loser][fa.S_PHASE] == fa.PH_FAULT and run.states[loser][fa.S_N_LOST] == 1
    if winner == 0:  # the first on heard the other's claim and rejected it
        assert run.states[0][fa.S_N_COLLISION] == 1


# --- the state machine directly --------------------------------------------------------------

def _held_base() -> list[int]:
    st = fa.addr_state(42, 1)
    buf = bytearray(8)
    t = 0
    while st[fa.S_PHASE] != fa.PH_HELD:
        fa.addr_step(st, t, 0, buf)
        t += 1
    return st


@pytest.mark.parametrize(("what", "can_id", "data", "code"), [
    ("short DLC", frames.ID_ADDR_CLAIM, _claim_bytes(5, 2)[:7], fa.REJ_DLC),
    ("CRC", frames.ID_ADDR_CLAIM, bytes([_claim_bytes(5, 2)[0] ^ 1]) + _claim_bytes(5, 2)[1:],
     fa.REJ_CRC),
    ("claim with serial 0", frames.ID_ADDR_CLAIM, _raw_frame(frames.ID_ADDR_CLAIM, 0, 2),
     fa.REJ_RANGE),
    ("address 0", frames.ID_ADDR_CLAIM, _raw_frame(frames.ID_ADDR_CLAIM, 5, 0), fa.REJ_RANGE),
    ("address 65", frames.ID_ADDR_CLAIM, _raw_frame(frames.ID_ADDR_CLAIM, 5, 65),
     fa.REJ_RANGE),
    ("counter 15", frames.ID_ADDR_CLAIM, _counter_15(_claim_bytes(5, 2)), fa.REJ_RANGE),
    ("reason 4", frames.ID_ADDR_GRANT, _raw_frame(frames.ID_ADDR_GRANT, 5, 2, 2, 4),
     fa.REJ_RANGE),
    ("OPEN with a serial", frames.ID_ADDR_GRANT, _grant_bytes(5, 2, frames.ADDR_OPEN, 0),
     fa.REJ_RANGE),
    ("GRANTED with a reason", frames.ID_ADDR_GRANT,
     _grant_bytes(5, 2, frames.ADDR_GRANTED, frames.ADDR_REASON_TAKEN), fa.REJ_RANGE),
    ("REJECTED without a reason", frames.ID_ADDR_GRANT,
     _grant_bytes(5, 2, frames.ADDR_REJECTED, 0), fa.REJ_RANGE),
    ("verdict 3", frames.ID_ADDR_GRANT, _grant_bytes(5, 2, 3, 0), fa.REJ_RANGE),
])
def test_malformed_frames_are_rejected_and_counted(what: str, can_id: int, data: bytes,
                                                   code: int) -> None:
    st = _held_base()
    before = list(st)
    assert fa.addr_receive(st, can_id, len(data), data, 100, 0) == code, what
    assert st[fa.S_N_FRAME] == 1
    st[fa.S_N_FRAME] = 0
    assert st == before  # nothing else changed


def test_other_ids_are_not_addressing_frames() -> None:
    st = _held_base()
    assert fa.addr_receive(st, 0x101, 8, bytes(8), 100, 0) == fa.NOT_ADDRESSING
    assert st[fa.S_N_FRAME] == 0


def test_invitations_are_ignored_while_the_chain_input_is_low() -> None:
    st = fa.addr_state(77, 0)
    buf = bytearray(8)
    invite = _grant_bytes(0, 2, frames.ADDR_OPEN, 0)
    assert fa.addr_receive(st, frames.ID_ADDR_GRANT, 8, invite, 0, 0) == frames.KIND_ADDR_GRANT
    assert st[fa.S_OFFER] == 0 and fa.addr_step(st, 1, 1, buf) == 0  # no offer: no claim
    fa.addr_receive(st, frames.ID_ADDR_GRANT, 8, invite, 2, 1)
    assert st[fa.S_OFFER] == 2 and fa.addr_step(st, 3, 1, buf) == frames.ID_ADDR_CLAIM


def test_frames_decode_with_the_dbc() -> None:
    db = cantools.database.load_file(str(ROOT / "dbc" / "softarm.dbc"), strict=True)
    st = _held_base()
    buf = bytearray(8)
    assert fa.addr_step(st, 1000, 0, buf) == frames.ID_ADDR_GRANT  # the base invites
    assert db.decode_message(frames.ID_ADDR_GRANT, bytes(buf), decode_choices=False) == {
        "Crc": buf[0], "Counter": st[fa.S_COUNTER_GRANT], "Serial": 0, "Address": 2,
        "Verdict": frames.ADDR_OPEN, "Reason": 0}
    fa.addr_receive(st, frames.ID_ADDR_CLAIM, 8, _claim_bytes(frames.SERIAL_MAX, 2), 1001, 0)
    assert fa.addr_step(st, 1002, 0, buf) == 0  # the arbitration window is open
    assert fa.addr_step(st, 1003, 0, buf) == frames.ID_ADDR_GRANT
    assert db.decode_message(frames.ID_ADDR_GRANT, bytes(buf), decode_choices=False)[
        "Serial"] == frames.SERIAL_MAX
    claimant = fa.addr_state(frames.SERIAL_MAX, 0)
    fa.addr_receive(claimant, frames.ID_ADDR_GRANT, 8, _grant_bytes(0, 5, 0, 0), 0, 1)
    assert fa.addr_step(claimant, 1, 1, buf) == frames.ID_ADDR_CLAIM
    assert bytes(buf) == _claim_bytes(frames.SERIAL_MAX, 5)  # the codec's packing, byte for byte


def test_bad_serial_or_strap_names_the_field() -> None:
    for serial, strap in ((0, 0), (frames.SERIAL_MAX + 1, 0), (5, 2)):
        with pytest.raises(ValueError, match="serial"):
            fa.addr_state(serial, strap)
    with pytest.raises(ValueError, match="feed"):
        ChainLines([0], [1])
    with pytest.raises(ValueError, match="strap"):
        ChainLines([-1], [2])
    with pytest.raises(ValueError, match="serials"):
        PowerOnRun(3, serials=[5, 5, 6])
    with pytest.raises(ValueError, match="chain"):
        PowerOnRun(3, chain=ChainLines.straight(2))
    with pytest.raises(ValueError, match="n: must be"):
        PowerOnRun(65)


def test_steps_and_receives_allocate_nothing() -> None:
    """Blocks held by firmware/addressing.py after 1,000 and after 5,000 more steps (with a
    claim and an invitation received each ms): the same within the +-2 of
    tests/test_firmware_alloc.py (an int stored in the state replaces the one before it)."""
    base, claimant = fa.addr_state(3, 1), fa.addr_state(9, 0)
    buf = bytearray(8)
    claim = _claim_bytes(9, 2)
    invite = _grant_bytes(0, 2, frames.ADDR_OPEN, 0)

    def cycle(t0: int, steps: int) -> None:
        t = t0
        while t < t0 + steps:
            fa.addr_step(base, t, 0, buf)
            fa.addr_step(claimant, t, 1, buf)
            fa.addr_receive(base, frames.ID_ADDR_CLAIM, 8, claim, t, 0)
            fa.addr_receive(claimant, frames.ID_ADDR_GRANT, 8, invite, t, 1)
            t += 1

    deltas = []
    tracemalloc.start()
    try:
        cycle(10_000, 1000)  # warm up, traced, with times above the small-int cache
        for t0, steps in ((20_000, 1000), (30_000, 5000)):
            snap = tracemalloc.take_snapshot()
            cycle(t0, steps)
            deltas.append(sum(s.count_diff for s in
                              tracemalloc.take_snapshot().compare_to(snap, "lineno")
                              if s.traceback[0].filename == fa.__file__))
    finally:
        tracemalloc.stop()
    assert all(abs(d) <= 2 for d in deltas), deltas
