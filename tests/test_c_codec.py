"""The C frame codecs (firmware/c/codec.c) against the Python firmware (firmware/codec.py, issue
15): round_shift, msb_index, fixed_to_f32 and f32_to_fixed on their edge cases (0, ties,
carries, saturation, NaN, infinities, subnormals, huge values) and on 10^4 random inputs each
over the whole range; encode, pack, unpack, in_range, to_fixed and TxFrame's encode and pack on
every frame of ``frames.arm_bus(64)``, ``frames.arm_bus(64, fd=True)`` and
``frames.hil_bus(64)`` (every ID of the protocol; the layouts do not depend on N), 10^4 random
inputs per function and bus with the edge values of every signal (raw_min, raw_max, one
beyond, the round-half points, wrapping counters), every byte of the buffer and every output
compared (``SOFTARM_C_SAMPLES=100000`` for 10^5); and the same checksum as the Python over
the stream of tests/c/sanitize_codec.c (random frame layouts) run under AddressSanitizer and
UBSan.

The C holds a float32 signal's raw value as its bit pattern in an int32_t where the Python
holds the same 32 bits as an int 0..2^32-1: raw values are compared modulo 2^32 for those
signals (codec.h). Where the C firmware cannot be built the tests skip with the reason;
under CI=true they fail instead.
"""

from __future__ import annotations

import math
import os
import random
import struct
from pathlib import Path

import c_checks
import pytest
from c_checks import any_i32, run_driver

from firmware import codec, e2e, frames
from firmware.codec import FrameCodec, TxFrame
from hil_sim import cfirmware

ROOT = Path(__file__).resolve().parents[1]
#: random inputs per function (SOFTARM_C_SAMPLES overrides: 100000 for the long check)
SAMPLES = int(os.environ.get("SOFTARM_C_SAMPLES", "10000"))
#: rounds of the sanitizer driver's stream checked against the Python
STREAM_ROUNDS = max(2000, SAMPLES // 2)
#: firmware/c/codec.h's CODEC_SIGNALS_MAX: the random stream's signals per frame and values
#: per fill, as tests/c/sanitize_codec.c draws them
SIGNALS_MAX = max(len(f.signals) for f in frames.arm_bus(frames.MAX_MODULES).frames)
I32_MIN = -(1 << 31)
I32_MAX = (1 << 31) - 1
U32 = 0xFFFFFFFF
U64 = (1 << 64) - 1
#: C field -> Python attribute where the names differ
ALIASES = {"is_signed": "signed"}
BUSES = {"arm": frames.arm_bus(frames.MAX_MODULES),
         "arm_fd": frames.arm_bus(frames.MAX_MODULES, fd=True),
         "hil": frames.hil_bus(frames.MAX_MODULES)}
#: the float32 patterns every float test sees: zeros, infinities, NaNs, subnormals, the
#: smallest and largest normals, halves, 2^31 and its neighbours, the FD range's limits
F32_EDGES = (0, 0x80000000, 0x7F800000, 0xFF800000, 0x7FC00000, 0xFFC00001, 0x7F800001,
             0x00000001, 0x807FFFFF, 0x00400000, 0x00800000, 0x80800000, 0x7F7FFFFF,
             0xFF7FFFFF, 0x3F000000, 0xBF000000, 0x3FC00000, 0xBFC00000, 0x3F800000,
             0x4F000000, 0xCF000000, 0x4EFFFFFF, 0xCEFFFFFF, 0x4F000001, 0x33000000,
             0x33000001, 0xB3000000, 0xB3000001, 0x32FFFFFF, 0x34000000, 0xB4000000,
             0x3EFFFFFF, 0x3F000001, 0xBEFFFFFF, 0xBF000001)


def i32(v: int) -> int:
    """The int32 with the low 32 bits of v."""
    v &= U32
    return v - (1 << 32) if v >> 31 else v


def c_codec(core, fc: FrameCodec):
    """A struct frame_codec filled from the Python codec."""
    lib, ffi = core
    c = ffi.new("struct frame_codec *")
    cfirmware.copy_to_c(ffi, c, fc, ALIASES)
    return c


def c_raw(fc: FrameCodec, raw: list[int]) -> list[int]:
    """A Python raw list in the C's format (float32 patterns as int32)."""
    return [i32(v) if fc.is_float[k] else v for k, v in enumerate(raw)]


def every_frame(bus: frames.Bus, count: int):
    """(frame index, codec) round-robin over the bus's frames, ``count`` in all."""
    codecs = [FrameCodec(fr) for fr in bus.frames]
    for n in range(count):
        yield n % len(codecs), codecs[n % len(codecs)]


_C_CODECS: dict[int, tuple] = {}


def c_codec_of(core, fc: FrameCodec):
    """c_codec of fc, built once per codec object."""
    held = _C_CODECS.get(id(fc))
    if held is None or held[0] is not fc:
        held = _C_CODECS[id(fc)] = (fc, c_codec(core, fc))
    return held[1]


# --- the primitives -----------------------------------------------------------------------

I32_EDGES = (0, 1, -1, 2, -2, 3, -3, I32_MAX, I32_MIN, I32_MAX - 1, I32_MIN + 1, 1 << 23,
             -(1 << 23), (1 << 24) - 1, 1 << 24, (1 << 24) + 1, (1 << 24) + 2, (1 << 24) + 3,
             -(1 << 24) - 1, -(1 << 24) - 3, (1 << 25) + 2, (1 << 25) + 6, (1 << 31) - 64,
             (1 << 31) - 65, (1 << 31) - 63, -(1 << 31) + 64, -(1 << 31) + 63, 0x55555555,
             -0x55555555, 0x00FFFFFF, 0x01FFFFFF, -0x01FFFFFF)


def round_shift_inputs(r: random.Random):
    u = r.random()
    if u < 0.4:
        return any_i32(r), r.randint(-31, 40)
    if u < 0.7:
        return r.randint(-(1 << 62) + 1, (1 << 62) - 1) >> r.randint(0, 61), r.randint(1, 62)
    n = r.randint(1, 40)  # exact halves: the round-half-up points
    return (2 * r.randint(-(1 << 20), 1 << 20) + 1) << (n - 1), n


def msb_inputs(r: random.Random):
    return (r.getrandbits(32) >> r.randint(0, 31),)


def to_f32_inputs(r: random.Random):
    return any_i32(r), r.choice((24, 24, 16, 30, r.randint(0, 126)))


def from_f32_inputs(r: random.Random):
    u = r.random()
    if u < 0.5:  # the whole range: NaN, infinities, subnormals and huge values included
        bits = r.getrandbits(32)
    elif u < 0.8:  # exponents where the fixed-point value is neither 0 nor saturated
        bits = (r.getrandbits(1) << 31) | (r.randint(96, 160) << 23) | r.getrandbits(23)
    else:  # exact halves and near-halves of the fixed-point grid
        fb = r.randint(0, 30)
        half = (2 * r.randint(-(1 << 22), 1 << 22) + 1) * 2.0 ** (-fb - 1)
        bits = struct.unpack("<I", struct.pack("<f", half))[0] + r.choice((0, 0, 1, -1))
        return bits & U32, fb
    return bits, r.choice((24, 24, 16, 30, r.randint(-30, 60)))


#: name -> (C arguments from a random source, edge arguments)
PRIMITIVES = {
    "round_shift": (round_shift_inputs,
                    [(x, n) for x in I32_EDGES for n in (-31, -7, -1, 0, 1, 2, 7, 14, 31, 32, 62)]
                    + [(x, n) for n in (1, 2, 7, 40) for x in ((1 << (n - 1)), -(1 << (n - 1)),
                                                               3 << (n - 1), -(3 << (n - 1)))]
                    + [(x, 62) for x in (1 << 61, -(1 << 61), (1 << 62) - 1, -(1 << 62) + 1)]
                    + [((1 << 62) - 1, 1), (-(1 << 62) + 1, 1)]),
    "msb_index": (msb_inputs, [(v,) for v in (0, 1, 2, 3, U32, 1 << 31, (1 << 31) - 1)]
                  + [(v,) for k in range(32) for v in (1 << k, (1 << k) - 1 or 1,
                                                        ((1 << k) + 1) & U32)]),
    "fixed_to_f32": (to_f32_inputs,
                     [(x, fb) for x in I32_EDGES for fb in (0, 1, 16, 24, 30, 31, 100, 126)]),
    "f32_to_fixed": (from_f32_inputs,
                     [(b, fb) for b in F32_EDGES for fb in (-30, -1, 0, 1, 16, 23, 24, 30, 31,
                                                            32, 60)]),
}


def python_primitive(name: str, args: tuple) -> int:
    """The Python's result in the C's type (fixed_to_f32: modulo 2^32)."""
    out = getattr(codec, name)(*args)
    return out & U32 if name == "fixed_to_f32" else out


def primitive_mismatches(lib, name: str, samples: int) -> list[tuple]:
    generate, edges = PRIMITIVES[name]
    r = random.Random(f"{name}/15")
    c_fn = getattr(lib, name)
    return [args for args in [*edges, *(generate(r) for _ in range(samples))]
            if c_fn(*args) != python_primitive(name, args)]


@pytest.mark.parametrize("name", sorted(PRIMITIVES))
def test_c_primitive_is_bit_exact_with_the_python(core, name: str):
    bad = primitive_mismatches(core[0], name, SAMPLES)
    assert bad == [], f"{name}: {len(bad)} mismatches, e.g. {bad[:3]}"


def test_fixed_to_f32_outside_its_domain_is_the_python_modulo_2_32(core):
    """frac_bits beyond 126 (the Python's result is no float32 pattern, a negative int or
    more than 32 bits): the C gives the same bits modulo 2^32."""
    lib = core[0]
    r = random.Random(4)
    cases = [(any_i32(r), r.choice((127, 150, 300, -1, -97, -1000, 1 << 20)))
             for _ in range(SAMPLES // 10)]
    assert any(codec.fixed_to_f32(*a) < 0 or codec.fixed_to_f32(*a) > U32 for a in cases)
    assert [lib.fixed_to_f32(*a) for a in cases] == [codec.fixed_to_f32(*a) & U32
                                                     for a in cases]


def test_the_float_primitives_are_ieee_754_in_their_domain():
    """The reference itself: fixed_to_f32 is struct.pack('<f') (round-half-to-even) of
    fx * 2^-frac_bits, f32_to_fixed the round-half-up of the float's exact value times
    2^frac_bits, saturated (NaN and infinities by sign); on the primitives' random inputs."""
    r = random.Random(12)
    for _ in range(SAMPLES):
        fx, fb = to_f32_inputs(r)
        assert codec.fixed_to_f32(fx, fb) == struct.unpack(
            "<I", struct.pack("<f", math.ldexp(fx, -fb)))[0], (fx, fb)
        bits, fb = from_f32_inputs(r)
        exp = (bits >> 23) & 0xFF
        if exp == 0xFF:
            want = I32_MIN if bits >> 31 else I32_MAX
        else:
            value = struct.unpack("<f", struct.pack("<I", bits))[0]
            want = min(max(math.floor(math.ldexp(value, fb) + 0.5), I32_MIN), I32_MAX)
            if exp == 0:
                want = 0
        assert codec.f32_to_fixed(bits, fb) == want, (hex(bits), fb)


# --- the frame functions ------------------------------------------------------------------

def fixed_value(r: random.Random, fc: FrameCodec, k: int) -> int:
    """An fx for signal k: inside the range, on its limits and one beyond, on a
    round-half point, or any int32."""
    if fc.is_float[k]:
        lo, hi = fc.raw_min[k], fc.raw_max[k]
        return r.choice((r.randint(lo, hi), r.randint(lo, hi), lo, hi, lo - 1, hi + 1, 0,
                         any_i32(r)))
    sh = fc.shift[k]
    lo, hi = fc.raw_min[k] << sh, fc.raw_max[k] << sh
    half = (1 << sh) >> 1
    u = r.random()
    if u < 0.4:
        v = r.randint(lo, hi)
    elif u < 0.7:
        v = r.choice((lo, hi, lo - 1, hi + 1, lo - half, hi + half, lo - half - 1,
                      hi + half - 1, half, -half, half - 1, 0))
    else:
        v = any_i32(r)
    return max(I32_MIN, min(I32_MAX, v))


def raw_value(r: random.Random, fc: FrameCodec, k: int) -> int:
    """A raw value for signal k (float32: a pattern, as 0..2^32-1 or as int32)."""
    if fc.is_float[k]:
        bits = r.choice((r.getrandbits(32), r.choice(F32_EDGES),
                         codec.fixed_to_f32(r.randint(fc.raw_min[k], fc.raw_max[k]),
                                            fc.fw_frac_bits[k])))
        return bits if r.random() < 0.5 else i32(bits)
    lo, hi = fc.raw_min[k], fc.raw_max[k]
    return r.choice((r.randint(lo, hi), r.randint(lo, hi), lo, hi, lo - 1, hi + 1,
                     (1 << fc.size[k]) - 1, -(1 << fc.size[k]), any_i32(r)))


def counter_value(r: random.Random) -> int:
    return r.choice((r.randrange(15), r.randrange(15), 14, 15, any_i32(r)))


def frame_bytes(r: random.Random, fc: FrameCodec) -> bytearray:
    """A frame's bytes: random, all zeros or all ones, or a packed frame of raw values."""
    u = r.random()
    if u < 0.5:
        return bytearray(r.randbytes(fc.length))
    if u < 0.6:
        return bytearray([r.choice((0, 0xFF))] * fc.length)
    buf = bytearray(fc.length)
    fc.pack([raw_value(r, fc, k) for k in range(fc.n_signals)], buf, counter_value(r))
    return buf


def unpacked_raw(r: random.Random, fc: FrameCodec) -> list[int]:
    """Raw values as unpack gives them, some with one signal set to a range edge."""
    raw = [0] * fc.n_signals
    fc.unpack(frame_bytes(r, fc), raw)
    if r.random() < 0.5:
        k = r.randrange(fc.n_signals)
        if fc.is_float[k]:
            lo, hi = fc.raw_min[k], fc.raw_max[k]
            raw[k] = codec.fixed_to_f32(r.choice((lo, hi, lo - 1, hi + 1, 0)),
                                        fc.fw_frac_bits[k])
            raw[k] = r.choice((raw[k], raw[k] + 1, raw[k] - 1, r.choice(F32_EDGES))) & U32
        else:
            raw[k] = r.choice((fc.raw_min[k], fc.raw_max[k], fc.raw_min[k] - 1,
                               fc.raw_max[k] + 1))
    return raw


def check_encode(core, fc, r) -> bool:
    lib, ffi = core
    fx = [any_i32(r)] * 2 + [fixed_value(r, fc, k) for k in range(2, fc.n_signals)]
    counter = counter_value(r)
    junk = r.randbytes(lib.CODEC_BYTES_MAX)
    buf = bytearray(junk[:fc.length])
    cbuf = ffi.new("uint8_t[]", list(junk))
    ret = fc.encode(fx, buf, counter)
    cret = lib.frame_codec_encode(c_codec_of(core, fc), fc.can_id, fx, cbuf, counter)
    return cret == ret and bytes(cbuf) == bytes(buf) + junk[fc.length:]


def check_pack(core, fc, r) -> bool:
    lib, ffi = core
    raw = [any_i32(r)] * 2 + [raw_value(r, fc, k) for k in range(2, fc.n_signals)]
    counter = counter_value(r)
    junk = r.randbytes(lib.CODEC_BYTES_MAX)
    buf = bytearray(junk[:fc.length])
    cbuf = ffi.new("uint8_t[]", list(junk))
    ret = fc.pack(raw, buf, counter)
    cret = lib.frame_codec_pack(c_codec_of(core, fc), fc.can_id, c_raw(fc, raw), cbuf, counter)
    return cret == ret and bytes(cbuf) == bytes(buf) + junk[fc.length:]


def check_unpack(core, fc, r) -> bool:
    lib, ffi = core
    buf = frame_bytes(r, fc)
    raw = [0] * fc.n_signals
    fc.unpack(buf, raw)
    craw = ffi.new("int32_t[]", [0x5A5A5A5A] * lib.CODEC_SIGNALS_MAX)
    lib.frame_codec_unpack(c_codec_of(core, fc), ffi.from_buffer("uint8_t[]", buf), craw)
    return list(craw) == c_raw(fc, raw) + [0x5A5A5A5A] * (lib.CODEC_SIGNALS_MAX - fc.n_signals)


def check_in_range(core, fc, r) -> bool:
    lib, _ = core
    raw = unpacked_raw(r, fc)
    return bool(lib.frame_codec_in_range(c_codec_of(core, fc), c_raw(fc, raw))) == \
        fc.in_range(raw)


def check_to_fixed(core, fc, r) -> bool:
    lib, ffi = core
    raw = unpacked_raw(r, fc)
    fx = [0x5A5A5A5A] * fc.n_signals
    fc.to_fixed(raw, fx)
    cfx = ffi.new("int32_t[]", [0x5A5A5A5A] * lib.CODEC_SIGNALS_MAX)
    lib.frame_codec_to_fixed(c_codec_of(core, fc), c_raw(fc, raw), cfx)
    return list(cfx)[:fc.n_signals] == fx


CHECKS = {"encode": check_encode, "pack": check_pack, "unpack": check_unpack,
          "in_range": check_in_range, "to_fixed": check_to_fixed}


def frame_mismatches(core, bus: str, name: str, samples: int) -> tuple[int, list[str]]:
    """(frames covered, the frames and sample numbers where C and Python differ)."""
    r = random.Random(f"{bus}/{name}/15")
    covered = set()
    bad = []
    for n, (index, fc) in enumerate(every_frame(BUSES[bus], samples)):
        covered.add(index)
        if not CHECKS[name](core, fc, r):
            bad.append(f"{fc.name}#{n}")
    return len(covered), bad


@pytest.mark.parametrize("name", sorted(CHECKS))
@pytest.mark.parametrize("bus", sorted(BUSES))
def test_c_frame_function_is_bit_exact_on_every_frame(core, bus: str, name: str):
    covered, bad = frame_mismatches(core, bus, name, SAMPLES)
    assert covered == len(BUSES[bus].frames) and bad == [], \
        f"{bus} {name}: {len(bad)} of {SAMPLES} differ, e.g. {bad[:5]}"


def test_the_random_frames_reach_saturation_ranges_and_the_rejections():
    """The inputs are not vacuous: encode and pack saturate and stay exact, in_range gives
    both answers on every bus (FD: NaN and out-of-range floats too)."""
    for bus in BUSES.values():
        r = random.Random(2)
        sat, exact, inside, outside = 0, 0, 0, 0
        for _, fc in every_frame(bus, 3000):
            buf = bytearray(fc.length)
            n = fc.encode([0, 0] + [fixed_value(r, fc, k) for k in range(2, fc.n_signals)],
                          buf, 0)
            sat += n > 0
            exact += n == 0
            ok = fc.in_range(unpacked_raw(r, fc))
            inside += ok
            outside += not ok
        assert min(sat, exact, inside, outside) > 100, (bus.name, sat, exact, inside, outside)


def test_tx_frames_are_bit_exact_over_counter_wraps(core):
    """TxFrame.encode / pack from the initial counter over several wraps 14 -> 0 on every
    frame of every bus: the returned count, every byte of buf and the counter."""
    lib, ffi = core
    r = random.Random(7)
    steps = 0
    every = [fr for bus in BUSES.values() for fr in bus.frames]
    per_frame = max(40, -(-SAMPLES // len(every)))  # three wraps at least
    for bus in BUSES.values():
        for fr in bus.frames:
            tx = TxFrame(fr)
            ctx = ffi.new("struct tx_frame *")
            cfirmware.copy_to_c(ffi, ctx, tx, ALIASES)
            layout = c_codec(core, tx.codec)  # the const codec the frame points to
            ctx.codec = layout
            for _ in range(per_frame):
                fc = tx.codec
                if r.random() < 0.5:
                    fx = [0, 0] + [fixed_value(r, fc, k) for k in range(2, fc.n_signals)]
                    ret, cret = tx.encode(fx), lib.tx_frame_encode(ctx, fx)
                else:
                    raw = [0, 0] + [raw_value(r, fc, k) for k in range(2, fc.n_signals)]
                    ret, cret = tx.pack(raw), lib.tx_frame_pack(ctx, c_raw(fc, raw))
                assert (cret, ctx.counter, bytes(ctx.buf[0:tx.length])) == \
                    (ret, tx.counter, bytes(tx.buf)), (fr.name, steps)
                steps += 1
    assert steps >= SAMPLES


def test_the_codec_struct_holds_the_python_tables(core):
    """copy_to_c fills every table of the codec and copy_from_c gives them back (the C
    codec is the layout: FrameCodec's fields but the name and the CAN ID); the C sizes hold
    every frame of the protocol and its layouts stay in the C's domain (integer signals of
    at most 31 bits unsigned or 32 signed, float32 signals of 32 bits, shifts within
    -31..31, to_fixed's raw << shift within int32)."""
    lib, ffi = core
    c_fields = {ALIASES.get(name, name) for name, _ in ffi.typeof("struct frame_codec").fields}
    assert c_fields == set(vars(FrameCodec(frames.arm_bus(1).frames[0]))) - {"name", "can_id"}
    assert (lib.CODEC_HEADER_SIGNALS, lib.F32_SIGN, lib.F32_MANT_MASK, lib.F32_HIDDEN,
            lib.F32_EXP_BIAS) == (frames.E2E_HEADER_SIGNALS, codec.F32_SIGN,
                                  codec.F32_MANT_MASK, codec.F32_HIDDEN, codec.F32_EXP_BIAS)
    every = [fr for bus in BUSES.values() for fr in bus.frames]
    assert max(len(fr.signals) for fr in every) == lib.CODEC_SIGNALS_MAX
    assert max(fr.length for fr in every) == lib.CODEC_BYTES_MAX
    for fr in every:
        fc = FrameCodec(fr)
        back = FrameCodec(fr)
        for name in ("start", "size", "signed", "is_float", "wraps", "shift", "fw_frac_bits",
                     "raw_min", "raw_max"):
            setattr(back, name, [-99] * fc.n_signals)
        back.length = back.n_signals = -99
        cfirmware.copy_from_c(ffi, c_codec(core, fc), back, ALIASES)
        assert vars(back) == vars(fc), fr.name
        for k in range(fc.n_signals):
            if fc.is_float[k]:
                assert fc.size[k] == 32
            else:
                assert fc.size[k] <= (32 if fc.signed[k] else 31)
                widest = 1 << (fc.size[k] - 1) if fc.signed[k] else (1 << fc.size[k]) - 1
                assert widest << max(fc.shift[k], 0) <= I32_MAX + 1
            assert -31 <= fc.shift[k] <= 31 and fc.start[k] + fc.size[k] <= 8 * fc.length
            assert I32_MIN <= fc.raw_min[k] <= fc.raw_max[k] <= I32_MAX


def test_the_check_sees_a_difference(core, monkeypatch):
    """The comparisons are not vacuous: a Python codec off by one LSB in the rounding, in
    the field extraction, in the range check or in the counter is caught."""
    shift = codec.round_shift
    monkeypatch.setattr(codec, "round_shift", lambda x, n: shift(x, n) + (n in (7, -7)))
    assert primitive_mismatches(core[0], "round_shift", 100)
    assert frame_mismatches(core, "arm", "encode", 200)[1]
    assert frame_mismatches(core, "arm", "to_fixed", 200)[1]
    monkeypatch.undo()
    get = codec._get_bits
    monkeypatch.setattr(codec, "_get_bits", lambda buf, start, size: get(buf, start, size) ^
                        (size == 17))
    assert frame_mismatches(core, "hil", "unpack", 200)[1]
    monkeypatch.undo()
    monkeypatch.setattr(codec, "f32_to_fixed", lambda bits, fb: 0)
    assert frame_mismatches(core, "arm_fd", "in_range", 200)[1]
    monkeypatch.undo()
    monkeypatch.setattr(e2e, "next_counter", lambda c: 0)
    with pytest.raises(AssertionError):
        test_tx_frames_are_bit_exact_over_counter_wraps(core)


# --- the sanitizer driver's stream --------------------------------------------------------

class Stream(c_checks.Stream):
    """The pseudo-random stream of tests/c/stream.h (xorshift64) and the draws of
    tests/c/sanitize_codec.c and tests/c/sanitize_rx_check.c."""

    def i62(self) -> int:
        return (self.u64() >> 2) - (1 << 61)


def random_codec(g: Stream, can_id: int) -> FrameCodec:
    """random_codec() of the drivers: the E2E header, then up to 6 signals of random kinds
    (float32, signed or unsigned integers of 1..32 bits, rolling counters) with random
    ranges and shifts, packed from bit 12 with gaps of 0..2 bits into 2..16 bytes."""
    fc = FrameCodec.__new__(FrameCodec)
    fc.name = "random"
    fc.can_id = can_id
    fc.length = 2 + g.u64() % 15
    table = {"start": [0, 8], "size": [8, 4], "signed": [0, 0], "is_float": [0, 0],
             "wraps": [0, 0], "shift": [0, 0], "fw_frac_bits": [0, 0], "raw_min": [0, 0],
             "raw_max": [255, 14]}
    pos = 12
    while len(table["start"]) < SIGNALS_MAX and pos < 8 * fc.length:
        room = 8 * fc.length - pos
        if room >= 32 and g.u64() % 4 == 0:
            size, signed, is_float, wraps, shift = 32, 1, 1, 0, 0
            fw = g.u64() % 31
            lo, hi = sorted((g.value(), g.value()))
        else:
            size = 1 + g.u64() % min(room, 32)
            signed = g.u64() % 2
            if not signed and size == 32:
                size = 31
            is_float, fw = 0, 0
            wraps = int(g.u64() % 5 == 0)
            top = (32 if signed else 31) - size
            shift = -8 + g.u64() % (top + 9)
            first, last = (-(1 << (size - 1)), (1 << (size - 1)) - 1) if signed else \
                (0, (1 << size) - 1)
            span = last - first + 1
            lo, hi = sorted((first + g.u64() % span, first + g.u64() % span))
            if g.u64() % 4 == 0:
                lo, hi = first, last
        for name, v in (("start", pos), ("size", size), ("signed", signed),
                        ("is_float", is_float), ("wraps", wraps), ("shift", shift),
                        ("fw_frac_bits", fw), ("raw_min", lo), ("raw_max", hi)):
            table[name].append(v)
        pos += size + g.u64() % 3
    for name, v in table.items():
        setattr(fc, name, v)
    fc.n_signals = len(table["start"])
    return fc


def codec_stream_checksum(rounds: int) -> int:
    """tests/c/sanitize_codec.c's checksum computed with the Python firmware."""
    g = Stream()
    total = 0
    for _ in range(rounds):
        n = -31 + g.u64() % 94
        x = g.i62() if n > 0 else g.value()
        total += codec.round_shift(x, n)
        total += codec.msb_index((g.u64() & U32) >> (g.u64() % 32))
        v = g.value()
        total += codec.fixed_to_f32(v, g.u64() % 127)
        bits = g.u64() & U32
        total += codec.f32_to_fixed(bits, g.u64() % 64 - 16)
        fc = random_codec(g, g.u64() % 0x800)
        fx = g.values(SIGNALS_MAX)
        counter = g.u64() % 16
        buf = bytearray([0xA5] * fc.length)
        total += fc.encode(fx, buf, counter) + sum(buf) + 0xA5 * (16 - fc.length)
        raw = g.values(SIGNALS_MAX)
        buf = bytearray([0xA5] * fc.length)
        total += fc.pack(raw, buf, counter) + sum(buf) + 0xA5 * (16 - fc.length)
        for data in (bytes(g.u64() & 0xFF for _ in range(16)), bytes(buf)):
            out = [0] * fc.n_signals
            fc.unpack(data, out)
            total += sum(c_raw(fc, out)) + fc.in_range(out)
            fc.to_fixed(out, fx)
            total += sum(fx[:fc.n_signals])
        tx = TxFrame.__new__(TxFrame)
        tx.codec, tx.can_id, tx.length = fc, fc.can_id, fc.length
        tx.buf = bytearray(fc.length)
        tx.counter = g.u64() % 15
        for _ in range(4):
            total += tx.encode(g.values(SIGNALS_MAX)) + tx.pack(g.values(SIGNALS_MAX)) + \
                sum(tx.buf) + tx.counter
    return total & U64


def test_the_stream_runs_clean_under_the_sanitizers_with_the_python_checksum(tmp_path: Path):
    out = run_driver("sanitize_codec", tmp_path, str(STREAM_ROUNDS))
    assert int(out) == codec_stream_checksum(STREAM_ROUNDS)
