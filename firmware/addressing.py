"""Chain addressing of one module: its position along the arm learnt from the chain itself.

Every module has a unique serial number (1..2^30-1) and no configured index. As in the daisy
chains of battery-management and LIN slaves, two wires carry the position:

- the strap input: 1 on the base module only (its socket on the arm's base ties it high);
- the chain line: an output of every module to the next one's chain input, low at power-on
  and raised once the module holds its address (it enables the next module's claim).

The address is the index i = 1..N of docs and firmware/frames.py: ModuleTip_i has ID
0x100 + i, and so on. Two frames (firmware/frames.py, docs/protocol.md) carry the protocol:
``AddrClaim`` (Serial, Address) and ``AddrGrant`` (Serial, Address, Verdict, Reason).

Protocol (times in ms of the module's own clock; ``P`` = frames.ADDRESSING_PERIOD_MS = 20):

1. The base module (strap 1) claims address 1, ``BASE_CLAIMS`` times P ms apart. It holds
   it when they went out and, ``ARB_MS`` after the last, no lower serial claimed address 1 (two
   strapped modules: the lower serial wins, the other one counts its loss and stops: FAULT).
2. A module holding address a raises its chain line and sends ``AddrGrant(OPEN, a + 1)``
   every P ms (``INVITE_FAST`` times, then every ``INVITE_SLOW_MS``) while it has no
   successor: the end of the addressed chain.
3. A module whose chain input is high takes the Address of an OPEN invitation heard while its
   chain input was high and claims it: ``AddrClaim(a + 1, serial)`` at once, then every P ms
   while unanswered.
4. The chain's end (the holder of a) collects the claims for a + 1 during ``ARB_MS`` from the
   first and confirms the lowest serial: ``AddrGrant(GRANTED, a + 1, serial)``, repeated for
   each repeated claim of that serial (its confirmation was lost); every other serial in the
   window is rejected with Reason COLLISION. The claimant holds a + 1 when it hears its
   GRANTED; a REJECTED (or a GRANTED of a + 1 to another serial) sends it back to wait for
   the next invitation.

Rejected and counted by the modules that hold the chain (never by the host alone), one
designated module answering each claim: a claim for an address held by another serial
(TAKEN: the holder of that address), a claim for an address beyond the chain's end whose
chain line cannot be enabled (NOT_ENABLED: the chain's end), a claim that lost the serial
arbitration (COLLISION: the chain's end, or the base for address 1). Malformed frames (DLC,
E2E CRC, counter 15, a field out of range or inconsistent) are rejected before that.

Loss: every step is repeated until its answer is heard (claims every P ms, invitations every
P ms, a lost GRANTED is sent again when the claim repeats), and a repeated frame is harmless
(the protocol is idempotent), so the alive counter is sent (E2E profile 1) but not checked
for sequence: several modules send each ID.

State: one preallocated list of ``ADDR_STATE_LEN`` ints (``addr_state``), indices ``S_*``
below; counters at ``S_N_*``. ``addr_receive`` (a received frame) and ``addr_step`` (every
``STEP_MS`` ms: the chain input in, at most one frame out) allocate nothing; call both from
one context (on an MCU the receive interrupt queues addressing frames and the 1 kHz task
drains the queue before ``addr_step``), they must not preempt each other. Times ``now_ms`` are
the module's monotonic clock [ms] (an int; the C twin firmware/c/addressing.{h,c} keeps it and
every state value in int64_t).
"""

from __future__ import annotations

from firmware import e2e, frames
from firmware.frames import (
    ADDR_ADDRESS_BIT,
    ADDR_GRANTED,
    ADDR_OPEN,
    ADDR_REASON_BIT,
    ADDR_REASON_COLLISION,
    ADDR_REASON_NONE,
    ADDR_REASON_NOT_ENABLED,
    ADDR_REASON_TAKEN,
    ADDR_REJECTED,
    ADDR_SERIAL_BIT,
    ADDR_VERDICT_BIT,
    ID_ADDR_CLAIM,
    ID_ADDR_GRANT,
    KIND_ADDR_CLAIM,
    KIND_ADDR_GRANT,
    SERIAL_MAX,
)

ADDR_MAX: int = frames.MAX_MODULES  #: addresses 1..ADDR_MAX
LENGTH: int = frames.CLASSIC_LENGTH  #: bytes of both frames
STEP_MS: int = frames.DYNAMIC_PERIOD_MS  #: addr_step runs every 1 ms (the dynamic task)
PERIOD_MS: int = frames.ADDRESSING_PERIOD_MS  #: claim and invitation repetition [ms]
INVITE_FAST: int = 50  #: invitations every PERIOD_MS (1 s), then every INVITE_SLOW_MS
INVITE_SLOW_MS: int = 200  #: invitation period of a chain's end that waited 1 s [ms]
ARB_MS: int = 2  #: arbitration window [ms]: claims for one address within it compete
BASE_CLAIMS: int = 2  #: claims of address 1 by the base before it holds it

#: phases
PH_WAIT: int = 0  #: no address, no claim (chain input low, or no invitation heard yet)
PH_CLAIM: int = 1  #: claiming S_OFFER
PH_HELD: int = 2  #: holding S_ADDRESS
PH_FAULT: int = 3  #: strapped module that lost address 1 to a lower serial: stays silent

#: addr_receive codes: > 0 the frame's kind; < 0 a malformed frame (counted in S_N_FRAME)
NOT_ADDRESSING: int = 0
REJ_DLC: int = -1
REJ_CRC: int = -2
REJ_RANGE: int = -3

# --- state indices ----------------------------------------------------------------------
S_SERIAL: int = 0  #: own serial number 1..SERIAL_MAX
S_STRAP: int = 1  #: strap input (1: the base module)
S_PHASE: int = 2  #: PH_*
S_ADDRESS: int = 3  #: held address 1..ADDR_MAX, 0 = none
S_OFFER: int = 4  #: address offered by an invitation heard with the chain input high, 0 = none
S_NEXT_TX: int = 5  #: time of the next claim or invitation [ms]
S_TX_COUNT: int = 6  #: claims (PH_CLAIM) or invitations (PH_HELD) sent since the phase began
S_LAST_TX: int = 7  #: time of the last claim [ms]
S_CHAIN_OUT: int = 8  #: level of the chain line to the next module (0/1)
S_SUCC: int = 9  #: serial confirmed as successor (address + 1), 0 = none yet
S_CAND: int = 10  #: lowest serial claiming address + 1 in the arbitration window, 0 = none
S_CAND_MS: int = 11  #: time the window opened [ms]
S_GRANT_PENDING: int = 12  #: 1: send GRANTED(address + 1, S_SUCC) at the next step
S_REJ_PENDING: int = 13  #: 1: send REJECTED(S_REJ_ADDR, S_REJ_SERIAL, S_REJ_REASON)
S_REJ_ADDR: int = 14
S_REJ_SERIAL: int = 15
S_REJ_REASON: int = 16
S_COUNTER_GRANT: int = 17  #: alive counter of the last AddrGrant sent
S_COUNTER_CLAIM: int = 18  #: alive counter of the last AddrClaim sent
S_HELD_MS: int = 19  #: time the address was taken [ms]
S_N_FRAME: int = 20  #: malformed addressing frames received
S_N_TAKEN: int = 21  #: claims rejected: address held (by this module)
S_N_NOT_ENABLED: int = 22  #: claims rejected: chain line not enabled (this is the chain's end)
S_N_COLLISION: int = 23  #: claims rejected: lost the serial arbitration (this module arbitrated)
S_N_LOST: int = 24  #: own claims rejected or lost to another serial
S_N_CLAIMS: int = 25  #: AddrClaim frames sent
S_N_GRANTS: int = 26  #: AddrGrant frames sent
ADDR_STATE_LEN: int = 27

_SERIAL_MASK: int = SERIAL_MAX
_ADDRESS_MASK: int = 0x7F
_VERDICT_MASK: int = 0x3
_REASON_MASK: int = 0x7


def addr_state(serial: int, strap: int) -> list[int]:
    """The preallocated state of a module with ``serial`` (1..SERIAL_MAX) and strap input
    ``strap`` (0/1), initialised by :func:`addr_init` (at initialisation only)."""
    st = [0] * ADDR_STATE_LEN
    if addr_init(st, serial, strap) != 0:
        raise ValueError(f"serial must be an int in 1..{SERIAL_MAX} and strap 0 or 1, got "
                         f"serial={serial!r}, strap={strap!r}")
    return st


def addr_init(st: list[int], serial: int, strap: int) -> int:
    """Power-on state into ``st``; 0, or -1 (``st`` untouched) for a serial outside
    1..SERIAL_MAX or a strap other than 0/1."""
    if serial < 1 or serial > SERIAL_MAX or (strap != 0 and strap != 1):
        return -1
    k = 0
    while k < ADDR_STATE_LEN:
        st[k] = 0
        k += 1
    st[S_SERIAL] = serial
    st[S_STRAP] = strap
    st[S_COUNTER_GRANT] = e2e.COUNTER_MAX  # the first frame sent has counter 0
    st[S_COUNTER_CLAIM] = e2e.COUNTER_MAX
    return 0


def _word(data: bytes | bytearray) -> int:
    """Bytes 0..7 of a frame as one little-endian 64-bit word."""
    w = 0
    k = LENGTH - 1
    while k >= 0:
        w = (w << 8) | data[k]
        k -= 1
    return w


def _emit(st: list[int], buf: bytearray, can_id: int, payload: int, counter_index: int) -> int:
    """Pack ``payload`` (bits 12..63 of the frame, in place) into ``buf`` with the next alive
    counter of ``st[counter_index]`` and the E2E CRC; returns ``can_id``."""
    k = 0
    while k < LENGTH:
        buf[k] = (payload >> (8 * k)) & 0xFF
        k += 1
    counter = e2e.next_counter(st[counter_index])
    st[counter_index] = counter
    e2e.protect(buf, LENGTH, can_id, counter)
    return can_id


def _grant(st: list[int], buf: bytearray, verdict: int, address: int, serial: int,
           reason: int) -> int:
    st[S_N_GRANTS] += 1
    return _emit(st, buf, ID_ADDR_GRANT,
                 (serial << ADDR_SERIAL_BIT) | (address << ADDR_ADDRESS_BIT)
                 | (verdict << ADDR_VERDICT_BIT) | (reason << ADDR_REASON_BIT),
                 S_COUNTER_GRANT)


def _reject(st: list[int], address: int, serial: int, reason: int, counter: int) -> None:
    """Count a rejected claim in ``st[counter]`` and queue its REJECTED answer."""
    st[counter] += 1
    st[S_REJ_PENDING] = 1
    st[S_REJ_ADDR] = address
    st[S_REJ_SERIAL] = serial
    st[S_REJ_REASON] = reason


def _lose(st: list[int]) -> None:
    """Own claim lost: back to waiting for an invitation (the base: FAULT)."""
    st[S_N_LOST] += 1
    st[S_OFFER] = 0
    st[S_PHASE] = PH_FAULT if st[S_STRAP] else PH_WAIT


def _take(st: list[int], address: int, now_ms: int) -> None:
    """Hold ``address``: raise the chain line, start inviting the next module."""
    st[S_PHASE] = PH_HELD
    st[S_ADDRESS] = address
    st[S_OFFER] = 0
    st[S_HELD_MS] = now_ms
    st[S_CHAIN_OUT] = 1 if address < ADDR_MAX else 0
    st[S_NEXT_TX] = now_ms
    st[S_TX_COUNT] = 0


def _on_claim(st: list[int], address: int, serial: int, now_ms: int) -> None:
    phase = st[S_PHASE]
    if phase == PH_CLAIM and address == 1 and st[S_OFFER] == 1 and serial != st[S_SERIAL]:
        # the base arbitrates address 1 itself (no module before it)
        if serial < st[S_SERIAL]:
            _lose(st)
        else:
            _reject(st, address, serial, ADDR_REASON_COLLISION, S_N_COLLISION)
        return
    if phase != PH_HELD:
        return
    own = st[S_ADDRESS]
    if address == own:
        _reject(st, address, serial, ADDR_REASON_TAKEN, S_N_TAKEN)
    elif address == own + 1:
        succ = st[S_SUCC]
        if succ != 0:
            if serial == succ:
                st[S_GRANT_PENDING] = 1  # its confirmation was lost: confirm again
            # any other serial: the successor itself rejects it (TAKEN)
            return
        cand = st[S_CAND]
        if cand == 0:
            st[S_CAND] = serial
            st[S_CAND_MS] = now_ms
        elif serial < cand:
            st[S_CAND] = serial
            _reject(st, address, cand, ADDR_REASON_COLLISION, S_N_COLLISION)
        elif serial > cand:
            _reject(st, address, serial, ADDR_REASON_COLLISION, S_N_COLLISION)
    elif address > own + 1 and st[S_SUCC] == 0:
        _reject(st, address, serial, ADDR_REASON_NOT_ENABLED, S_N_NOT_ENABLED)


def _on_grant(st: list[int], verdict: int, address: int, serial: int, now_ms: int,
              chain_in: int) -> None:
    phase = st[S_PHASE]
    if verdict == ADDR_OPEN:
        if (phase == PH_WAIT or phase == PH_CLAIM) and chain_in and not st[S_STRAP]:
            if phase == PH_CLAIM and address != st[S_OFFER]:
                st[S_NEXT_TX] = now_ms  # the chain's end moved on: claim the new offer now
            st[S_OFFER] = address
        return
    if phase != PH_CLAIM or address != st[S_OFFER]:
        return
    if serial == st[S_SERIAL]:
        if verdict == ADDR_GRANTED:
            _take(st, address, now_ms)
        else:
            _lose(st)
    elif verdict == ADDR_GRANTED:
        _lose(st)  # the address went to another serial


def addr_receive(st: list[int], can_id: int, dlc: int, data: bytes | bytearray, now_ms: int,
                 chain_in: int) -> int:
    """Check and act on one received frame (``chain_in``: the chain input's level now).

    Returns NOT_ADDRESSING for any other ID, the kind (KIND_ADDR_GRANT / KIND_ADDR_CLAIM) of
    an accepted frame, or REJ_DLC / REJ_CRC / REJ_RANGE (counted in ``st[S_N_FRAME]``):
    DLC not 8 (or a shorter buffer), E2E CRC, counter 15, Serial 0 (a claim, a GRANTED or a
    REJECTED), Address outside 1..ADDR_MAX, an undefined Verdict or Reason, a Reason with
    OPEN or GRANTED or none with REJECTED, a Serial with OPEN.
    """
    if can_id != ID_ADDR_GRANT and can_id != ID_ADDR_CLAIM:
        return NOT_ADDRESSING
    if dlc != LENGTH or len(data) < LENGTH:
        st[S_N_FRAME] += 1
        return REJ_DLC
    if not e2e.crc_ok(data, LENGTH, can_id):
        st[S_N_FRAME] += 1
        return REJ_CRC
    w = _word(data)
    serial = (w >> ADDR_SERIAL_BIT) & _SERIAL_MASK
    address = (w >> ADDR_ADDRESS_BIT) & _ADDRESS_MASK
    verdict = (w >> ADDR_VERDICT_BIT) & _VERDICT_MASK
    reason = (w >> ADDR_REASON_BIT) & _REASON_MASK
    bad = e2e.counter_of(data) > e2e.COUNTER_MAX or address < 1 or address > ADDR_MAX
    if can_id == ID_ADDR_CLAIM:
        bad = bad or serial == 0
    elif verdict == ADDR_OPEN:
        bad = bad or serial != 0 or reason != ADDR_REASON_NONE
    elif verdict == ADDR_GRANTED:
        bad = bad or serial == 0 or reason != ADDR_REASON_NONE
    elif verdict == ADDR_REJECTED:
        bad = bad or serial == 0 or reason < ADDR_REASON_TAKEN or reason > ADDR_REASON_COLLISION
    else:
        bad = True
    if bad:
        st[S_N_FRAME] += 1
        return REJ_RANGE
    if can_id == ID_ADDR_CLAIM:
        _on_claim(st, address, serial, now_ms)
        return KIND_ADDR_CLAIM
    _on_grant(st, verdict, address, serial, now_ms, chain_in)
    return KIND_ADDR_GRANT


def addr_step(st: list[int], now_ms: int, chain_in: int, buf: bytearray) -> int:
    """One step at ``now_ms`` with the chain input's level ``chain_in`` (0/1): phase changes,
    then at most one frame packed into ``buf`` (8 bytes). Returns the frame's CAN ID to send
    (ID_ADDR_GRANT / ID_ADDR_CLAIM), or 0 if none. The chain line to set afterwards is
    ``st[S_CHAIN_OUT]``."""
    phase = st[S_PHASE]
    if phase == PH_WAIT:
        if st[S_STRAP]:
            st[S_OFFER] = 1
        if st[S_OFFER] != 0 and (chain_in or st[S_STRAP]):
            st[S_PHASE] = PH_CLAIM
            st[S_NEXT_TX] = now_ms
            st[S_TX_COUNT] = 0
    elif phase == PH_CLAIM:
        if not st[S_STRAP] and not chain_in:
            st[S_PHASE] = PH_WAIT  # the module before it went away
            st[S_OFFER] = 0
        elif st[S_STRAP] and st[S_TX_COUNT] >= BASE_CLAIMS and now_ms - st[S_LAST_TX] >= ARB_MS:
            _take(st, 1, now_ms)
    elif phase == PH_HELD:
        if st[S_SUCC] == 0 and st[S_CAND] != 0 and now_ms - st[S_CAND_MS] >= ARB_MS:
            st[S_SUCC] = st[S_CAND]
            st[S_CAND] = 0
            st[S_GRANT_PENDING] = 1
    phase = st[S_PHASE]
    if st[S_GRANT_PENDING]:
        st[S_GRANT_PENDING] = 0
        return _grant(st, buf, ADDR_GRANTED, st[S_ADDRESS] + 1, st[S_SUCC], ADDR_REASON_NONE)
    if st[S_REJ_PENDING]:
        st[S_REJ_PENDING] = 0
        return _grant(st, buf, ADDR_REJECTED, st[S_REJ_ADDR], st[S_REJ_SERIAL],
                      st[S_REJ_REASON])
    if phase == PH_CLAIM and now_ms - st[S_NEXT_TX] >= 0:
        st[S_TX_COUNT] += 1
        st[S_LAST_TX] = now_ms
        st[S_NEXT_TX] = now_ms + PERIOD_MS
        st[S_N_CLAIMS] += 1
        return _emit(st, buf, ID_ADDR_CLAIM,
                     (st[S_SERIAL] << ADDR_SERIAL_BIT) | (st[S_OFFER] << ADDR_ADDRESS_BIT),
                     S_COUNTER_CLAIM)
    if (phase == PH_HELD and st[S_CHAIN_OUT] and st[S_SUCC] == 0 and st[S_CAND] == 0
            and now_ms - st[S_NEXT_TX] >= 0):
        st[S_TX_COUNT] += 1
        st[S_NEXT_TX] = now_ms + (PERIOD_MS if st[S_TX_COUNT] < INVITE_FAST else INVITE_SLOW_MS)
        return _grant(st, buf, ADDR_OPEN, st[S_ADDRESS] + 1, 0, ADDR_REASON_NONE)
    return 0
