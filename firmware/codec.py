"""Allocation-free pack/unpack of SoftArm frames with shifts and masks only.

A ``FrameCodec`` is built at init from one ``firmware.frames.Frame``: it flattens the frame's
signals into parallel int lists (start bit, size, signedness, raw limits, shift), like the
const tables of the C port. After that every method works on preallocated buffers only:

- ``encode(fx, buf, counter) -> int``: firmware fixed-point values ``fx`` (index = signal index,
  formats per signal: Q24 m or m/s^2, Q30 quaternion, kPa Q16, plain int) -> raw by
  round-half-up right shift (or integer-only IEEE-754 float32 assembly for FD float signals),
  saturated to the signal range, packed into ``buf``, then counter and CRC written (E2E profile
  1). Returns the number of signals that saturated (0 = all exact).
- ``pack(raw, buf, counter) -> int``: the same from raw signal integers.
- ``unpack(buf, raw)``: every signal (Crc, Counter included) into ``raw``; signed signals are
  sign-extended, float32 signals give their 32-bit IEEE pattern.
- ``in_range(raw) -> bool``: every signal within [raw_min, raw_max] (float32: finite and within
  the range after conversion to fixed point).
- ``to_fixed(raw, fx)``: raw -> firmware fixed point (``raw << shift``; float32 bits -> fixed).

Signals use Intel byte order: bit ``b`` of the frame is bit ``b & 7`` of byte ``b >> 3``.
Entries 0 and 1 of ``fx``/``raw`` are the E2E header (Crc, Counter): ignored by encode/pack.

Preemption: a ``FrameCodec`` is only read after init, so one codec serves the receive
interrupt and both tasks at once, each on its own buffers; a ``TxFrame`` (its buffer and
counter) belongs to the one task that sends it. The C twin is firmware/c/codec.{h,c}.
"""

from __future__ import annotations

from firmware import e2e
from firmware.frames import E2E_HEADER_SIGNALS, Frame

INT32_MIN: int = -(1 << 31)
INT32_MAX: int = (1 << 31) - 1
F32_SIGN: int = 0x80000000
F32_MANT_MASK: int = 0x7FFFFF
F32_HIDDEN: int = 0x800000
F32_EXP_BIAS: int = 127


def round_shift(x: int, n: int) -> int:
    """Round-half-up arithmetic shift right by ``n`` bits (``n <= 0``: exact left shift)."""
    if n > 0:
        return (x + (1 << (n - 1))) >> n
    return x << -n


def msb_index(x: int) -> int:
    """Index of the highest set bit of ``0 < x < 2**32`` (a CLZ instruction on the MCU)."""
    e = 0
    if x >= 1 << 16:
        x >>= 16
        e += 16
    if x >= 1 << 8:
        x >>= 8
        e += 8
    if x >= 1 << 4:
        x >>= 4
        e += 4
    if x >= 1 << 2:
        x >>= 2
        e += 2
    if x >= 1 << 1:
        e += 1
    return e


def fixed_to_f32(fx: int, frac_bits: int) -> int:
    """IEEE-754 float32 bit pattern of the int32 fixed-point value ``fx * 2**-frac_bits``.

    Integer normalisation: find the MSB, shift the magnitude to 24 significant bits with
    round-half-to-even (the IEEE default, as struct.pack('<f') does), assemble sign, biased
    exponent and 23-bit mantissa. Exact for |fx| < 2**24.
    """
    if fx == 0:
        return 0
    sign = 0
    mag = fx
    if fx < 0:
        sign = F32_SIGN
        mag = -fx
    e = msb_index(mag)
    if e > 23:
        sh = e - 23
        m = mag >> sh
        rem = mag & ((1 << sh) - 1)
        half = 1 << (sh - 1)
        if rem > half or (rem == half and (m & 1) == 1):
            m += 1
            if m == 1 << 24:
                m >>= 1
                e += 1
    else:
        m = mag << (23 - e)
    return sign | ((e - frac_bits + F32_EXP_BIAS) << 23) | (m & F32_MANT_MASK)


def f32_to_fixed(bits: int, frac_bits: int) -> int:
    """Fixed-point int32 (``frac_bits`` fractional bits) of a float32 bit pattern.

    Round-half-up, saturated to int32; NaN and infinities saturate (to INT32_MIN if the sign
    bit is set, else INT32_MAX) so that a range check rejects them; zero and subnormals give 0.
    """
    exp = (bits >> 23) & 0xFF
    neg = (bits & F32_SIGN) != 0
    if exp == 0xFF:
        return INT32_MIN if neg else INT32_MAX
    if exp == 0:
        return 0
    m = (bits & F32_MANT_MASK) | F32_HIDDEN
    sh = exp - F32_EXP_BIAS - 23 + frac_bits  # value * 2**frac_bits = m * 2**sh
    if sh >= 8:
        return INT32_MIN if neg else INT32_MAX
    if neg:
        m = -m
    if sh < -26:
        return 0
    return round_shift(m, -sh)


def _put_bits(buf: bytearray, start: int, size: int, value: int) -> None:
    """OR the ``size`` low bits of ``value >= 0`` into ``buf`` at bit ``start`` (Intel)."""
    pos = start
    left = size
    while left > 0:
        bit = pos & 7
        n = 8 - bit
        if n > left:
            n = left
        buf[pos >> 3] |= (value & ((1 << n) - 1)) << bit
        value >>= n
        pos += n
        left -= n


def _get_bits(buf: bytes | bytearray, start: int, size: int) -> int:
    """The ``size``-bit unsigned field of ``buf`` at bit ``start`` (Intel)."""
    pos = start
    got = 0
    value = 0
    while got < size:
        bit = pos & 7
        n = 8 - bit
        if n > size - got:
            n = size - got
        value |= ((buf[pos >> 3] >> bit) & ((1 << n) - 1)) << got
        pos += n
        got += n
    return value


class FrameCodec:
    """Preallocated signal tables of one frame and its pack/unpack methods (see module doc)."""

    def __init__(self, frame: Frame) -> None:
        self.name: str = frame.name
        self.can_id: int = frame.can_id
        self.length: int = frame.length
        self.n_signals: int = len(frame.signals)
        n = self.n_signals
        self.start: list[int] = [0] * n
        self.size: list[int] = [0] * n
        self.signed: list[bool] = [False] * n
        self.is_float: list[bool] = [False] * n
        self.wraps: list[bool] = [False] * n
        self.shift: list[int] = [0] * n
        self.fw_frac_bits: list[int] = [0] * n
        self.raw_min: list[int] = [0] * n  # float32: limits in fixed point
        self.raw_max: list[int] = [0] * n
        for k, sig in enumerate(frame.signals):
            if sig.offset != 0.0:
                raise ValueError(f"{frame.name}.{sig.name}: offset must be 0 for the codec")
            if sig.start < 0 or sig.start + sig.size > 8 * frame.length:
                raise ValueError(f"{frame.name}.{sig.name}: bits outside the frame")
            self.start[k] = sig.start
            self.size[k] = sig.size
            self.signed[k] = sig.signed
            self.is_float[k] = sig.is_float
            self.wraps[k] = sig.wraps
            self.shift[k] = sig.shift
            self.fw_frac_bits[k] = sig.fw_frac_bits
            if sig.is_float:
                self.raw_min[k] = round(sig.minimum * 2**sig.fw_frac_bits)
                self.raw_max[k] = round(sig.maximum * 2**sig.fw_frac_bits)
            else:
                self.raw_min[k] = sig.raw_min
                self.raw_max[k] = sig.raw_max

    def _clear(self, buf: bytearray) -> None:
        k = 0
        while k < self.length:
            buf[k] = 0
            k += 1

    def _put_int(self, buf: bytearray, k: int, raw: int) -> int:
        """Saturate (or wrap) raw value of integer signal k and insert it; 1 if saturated."""
        sat = 0
        if self.wraps[k]:
            raw &= (1 << self.size[k]) - 1
        elif raw > self.raw_max[k]:
            raw = self.raw_max[k]
            sat = 1
        elif raw < self.raw_min[k]:
            raw = self.raw_min[k]
            sat = 1
        _put_bits(buf, self.start[k], self.size[k], raw & ((1 << self.size[k]) - 1))
        return sat

    def _put_fixed_as_f32(self, buf: bytearray, k: int, fx: int) -> int:
        sat = 0
        if fx > self.raw_max[k]:
            fx = self.raw_max[k]
            sat = 1
        elif fx < self.raw_min[k]:
            fx = self.raw_min[k]
            sat = 1
        _put_bits(buf, self.start[k], 32, fixed_to_f32(fx, self.fw_frac_bits[k]))
        return sat

    def encode(self, fx: list[int], buf: bytearray, counter: int) -> int:
        """Pack firmware fixed-point values, then counter and CRC; returns saturated count."""
        self._clear(buf)
        sat = 0
        k = E2E_HEADER_SIGNALS
        while k < self.n_signals:
            if self.is_float[k]:
                sat += self._put_fixed_as_f32(buf, k, fx[k])
            else:
                sat += self._put_int(buf, k, round_shift(fx[k], self.shift[k]))
            k += 1
        e2e.protect(buf, self.length, self.can_id, counter)
        return sat

    def pack(self, raw: list[int], buf: bytearray, counter: int) -> int:
        """Pack raw signal values (float32: bit patterns), then counter and CRC.

        Integer signals saturate to their range (rolling counters wrap); returns saturated count.
        """
        self._clear(buf)
        sat = 0
        k = E2E_HEADER_SIGNALS
        while k < self.n_signals:
            if self.is_float[k]:
                _put_bits(buf, self.start[k], 32, raw[k] & 0xFFFFFFFF)
            else:
                sat += self._put_int(buf, k, raw[k])
            k += 1
        e2e.protect(buf, self.length, self.can_id, counter)
        return sat

    def unpack(self, buf: bytes | bytearray, raw: list[int]) -> None:
        """Every signal's raw value into ``raw`` (signed ones sign-extended)."""
        k = 0
        while k < self.n_signals:
            v = _get_bits(buf, self.start[k], self.size[k])
            if self.signed[k] and not self.is_float[k] and v >> (self.size[k] - 1):
                v -= 1 << self.size[k]
            raw[k] = v
            k += 1

    def in_range(self, raw: list[int]) -> bool:
        """True if every signal of ``raw`` (from unpack) lies within its declared range."""
        k = 0
        while k < self.n_signals:
            v = raw[k]
            if self.is_float[k]:
                v = f32_to_fixed(v, self.fw_frac_bits[k])
            if v < self.raw_min[k] or v > self.raw_max[k]:
                return False
            k += 1
        return True

    def to_fixed(self, raw: list[int], fx: list[int]) -> None:
        """Raw values (from unpack) -> firmware fixed point, index by index."""
        k = 0
        while k < self.n_signals:
            if self.is_float[k]:
                fx[k] = f32_to_fixed(raw[k], self.fw_frac_bits[k])
            else:
                fx[k] = round_shift(raw[k], -self.shift[k])
            k += 1


class TxFrame:
    """One transmitted frame: its codec, preallocated buffer and alive counter state.

    ``encode(fx)`` / ``pack(raw)`` advance the counter (the first frame sent has counter 0),
    pack into ``buf`` and return the number of saturated signals; send ``buf[:length]``
    (``buf`` is exactly ``length`` bytes) with ID ``can_id``.
    """

    def __init__(self, frame: Frame) -> None:
        self.codec: FrameCodec = FrameCodec(frame)
        self.can_id: int = frame.can_id
        self.length: int = frame.length
        self.buf: bytearray = bytearray(frame.length)
        self.counter: int = e2e.COUNTER_MAX

    def encode(self, fx: list[int]) -> int:
        """Send-ready ``buf`` from firmware fixed-point values; returns saturated count."""
        self.counter = e2e.next_counter(self.counter)
        return self.codec.encode(fx, self.buf, self.counter)

    def pack(self, raw: list[int]) -> int:
        """Send-ready ``buf`` from raw signal values; returns saturated count."""
        self.counter = e2e.next_counter(self.counter)
        return self.codec.pack(raw, self.buf, self.counter)
