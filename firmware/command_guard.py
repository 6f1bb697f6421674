"""Protection of the rarely sent commands against corrupted frames that pass the 8-bit CRC.

HostCommand, HostTarget and FormationRef_i change seldom and are repeated every host period
(100 ms). A random corruption passes the E2E CRC-8 with probability 2^-8 (docs/protocol.md),
and HostTarget has no free bits for a longer CRC. So a receiver adopts a new value only once
two consecutive frames of that ID carry it (``confirm_raw``, then ``adopt_pending``): a
corrupted frame is then adopted only if the next frame is corrupted into the very same values
and passes the CRC too.
Targets are also checked for plausibility (``target_plausible_q24``): within the arm's reach,
and no further than a bound from the adopted target.

C-like: flat functions on preallocated int lists, no allocation. The ``state`` list of one
guarded frame holds ``2 * n + 2`` ints: ``[0:n]`` the adopted values, ``[n]`` 1 once a value
has been adopted, ``[n+1 : 2n+1]`` the pending values, ``[2n+1]`` 1 while one is pending.
"""

from __future__ import annotations

from firmware.fixmath import isqrt_u64


def guard_state(n: int) -> list[int]:
    """The preallocated state of a guarded frame with ``n`` values (at initialisation only)."""
    return [0] * (2 * n + 2)


def confirm_raw(raw: list[int], first: int, n: int, state: list[int]) -> int:
    """Feed one valid frame's values ``raw[first : first + n]``; 1 if they are confirmed: the
    pending values seen again, different from the adopted ones. The caller then adopts them
    (``adopt_pending``) or rejects them (``drop_pending``). Values equal to the adopted ones
    drop a pending value; other new values become pending.
    """
    i = 0
    same = state[n]
    while i < n and same:
        if raw[first + i] != state[i]:
            same = 0
        i += 1
    if same:
        state[2 * n + 1] = 0
        return 0
    pending = state[2 * n + 1]
    i = 0
    while i < n and pending:
        if raw[first + i] != state[n + 1 + i]:
            pending = 0
        i += 1
    if pending:
        return 1
    i = 0
    while i < n:
        state[n + 1 + i] = raw[first + i]
        i += 1
    state[2 * n + 1] = 1
    return 0


def matches_adopted(raw: list[int], first: int, n: int, state: list[int]) -> int:
    """1 if ``raw[first : first + n]`` are the adopted values."""
    if not state[n]:
        return 0
    i = 0
    while i < n:
        if raw[first + i] != state[i]:
            return 0
        i += 1
    return 1


def adopt_pending(state: list[int], n: int) -> None:
    """The confirmed pending values become the adopted ones."""
    i = 0
    while i < n:
        state[i] = state[n + 1 + i]
        i += 1
    state[n] = 1
    state[2 * n + 1] = 0


def drop_pending(state: list[int], n: int) -> None:
    """Forget the pending values (they failed a plausibility check)."""
    state[2 * n + 1] = 0


def dist3_q24(a: list[int], b: list[int]) -> int:
    """|a - b| of two Q24 vectors [m], Q24 (exact integer square root)."""
    dx = a[0] - b[0]
    dy = a[1] - b[1]
    dz = a[2] - b[2]
    return isqrt_u64(dx * dx + dy * dy + dz * dz)


def target_plausible_q24(target: list[int], reach_q24: int, previous: list[int], had: int,
                         step_max_q24: int) -> int:
    """1 if a target [Q24 m] lies within ``reach_q24`` of the base and, when a target was
    adopted before (``had``), within ``step_max_q24`` of that ``previous`` one (the caller
    scales the step with the host periods since the adopted target was last seen)."""
    if isqrt_u64(target[0] * target[0] + target[1] * target[1]
                 + target[2] * target[2]) > reach_q24:
        return 0
    if had and dist3_q24(target, previous) > step_max_q24:
        return 0
    return 1
