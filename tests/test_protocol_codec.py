"""Firmware codecs against cantools: every message, seeded random values, both directions."""

from __future__ import annotations

import ast
import inspect
import math
import random
import struct
import textwrap
from fractions import Fraction
from pathlib import Path

import cantools
import pytest

from firmware import codec, e2e, frames, params, rx_check
from firmware.codec import FrameCodec, TxFrame

ROOT = Path(__file__).resolve().parents[1]
N = frames.DEFAULT_MODULES
CASES = [
    ("softarm.dbc", frames.arm_bus(N)),
    ("softarm_fd.dbc", frames.arm_bus(N, fd=True)),
    ("hil_io.dbc", frames.hil_bus(N)),
]


def _db(name: str) -> cantools.database.can.Database:
    return cantools.database.load_file(str(ROOT / "dbc" / name), strict=True)


def _f32_bits(x: float) -> int:
    return struct.unpack("<I", struct.pack("<f", x))[0]


def _random_raw(rng: random.Random, fr: frames.Frame) -> list[int]:
    raw = []
    for sig in fr.signals:
        if sig.is_float:
            raw.append(_f32_bits(rng.uniform(sig.minimum, sig.maximum)))
        else:
            lo, hi = sig.raw_min, sig.raw_max
            raw.append(rng.choice((lo, hi, rng.randint(lo, hi), rng.randint(lo, hi))))
    return raw


@pytest.mark.parametrize(("dbc_name", "bus"), CASES, ids=[c[0] for c in CASES])
def test_every_message_both_directions(dbc_name: str, bus: frames.Bus) -> None:
    db = _db(dbc_name)
    rng = random.Random(dbc_name)
    for fr in bus.frames:
        msg = db.get_message_by_frame_id(fr.can_id)
        fw = FrameCodec(fr)
        buf = bytearray(fr.length)
        back = [0] * len(fr.signals)
        for _ in range(40):
            raw = _random_raw(rng, fr)
            counter = rng.randrange(15)
            assert fw.pack(raw, buf, counter) == 0
            decoded = msg.decode(bytes(buf), decode_choices=False)
            assert decoded["Counter"] == counter
            assert decoded["Crc"] == e2e.p01_crc(buf, fr.length, fr.can_id)
            for sig, r in zip(fr.signals[2:], raw[2:], strict=True):
                got = decoded[sig.name]
                if sig.is_float:
                    assert _f32_bits(got) == r
                else:  # exact, so certainly within half an LSB
                    assert abs(got - r * sig.factor) <= sig.factor / 2
                    assert got == r * sig.factor
            # cantools encode (physical values) -> firmware unpack: the same raw ints
            phys = {s.name: (struct.unpack("<f", struct.pack("<I", r))[0] if s.is_float
                             else r * s.factor) for s, r in zip(fr.signals, raw, strict=True)}
            phys["Counter"] = counter
            data = msg.encode(phys, scaling=True, strict=True)
            fw.unpack(data, back)
            assert back[1] == counter and back[0] == raw[0]
            assert back[2:] == raw[2:]
            assert fw.in_range(back)


def _fx_of(sig: frames.Signal, phys: float) -> int:
    return round(phys * 2**sig.fw_frac_bits)


@pytest.mark.parametrize(("dbc_name", "bus"), CASES, ids=[c[0] for c in CASES])
def test_fixed_point_encode_within_half_lsb(dbc_name: str, bus: frames.Bus) -> None:
    """Firmware values (Q24 m, Q30 quaternion, kPa Q16) -> shift -> cantools physical."""
    db = _db(dbc_name)
    rng = random.Random(1 + len(dbc_name))
    seen: set[int] = set()
    for fr in bus.frames:
        if fr.kind in seen:
            continue
        seen.add(fr.kind)
        tx = TxFrame(fr)
        msg = db.get_message_by_frame_id(fr.can_id)
        for _ in range(300):
            fx = [0] * len(fr.signals)
            for k, sig in enumerate(fr.signals[2:], start=2):
                fx[k] = _fx_of(sig, rng.uniform(sig.minimum, sig.maximum))
            assert tx.encode(fx) == 0
            decoded = msg.decode(bytes(tx.buf), decode_choices=False)
            for k, sig in enumerate(fr.signals[2:], start=2):
                exact = fx[k] / 2**sig.fw_frac_bits
                tol = 2.0**-25 if sig.is_float else sig.factor / 2  # float32 of |x| < 0.5
                assert abs(decoded[sig.name] - exact) <= tol, (fr.name, sig.name)


def test_round_half_up_and_saturation_never_wraps() -> None:
    tip = next(f for f in frames.arm_bus(3).frames if f.name == "ModuleTip_01")
    fw = FrameCodec(tip)
    buf = bytearray(8)
    out = [0] * 5
    cases = [(64, 1), (63, 0), (-64, 0), (-65, -1), (128, 1), (192, 2)]
    for fx, raw in cases:
        assert fw.encode([0, 0, fx, -fx, 0], buf, 0) == 0
        fw.unpack(buf, out)
        assert out[2] == raw
        assert out[3] == codec.round_shift(-fx, 7)
    # 0.6 m and -0.7 m saturate at the range ends, 200 m too (no wrap)
    assert fw.encode([0, 0, int(0.6 * 2**24), int(-0.7 * 2**24), 200 << 24], buf, 1) == 3
    fw.unpack(buf, out)
    assert out[2:] == [65535, -65536, 65535]
    status = next(f for f in frames.arm_bus(3).frames if f.name == "ModuleStatus_01")
    fs = FrameCodec(status)
    raw = [0, 0, frames.STATE_RUNNING, 0x81, 70, 2049, 2047 + 3, 259, 17]
    assert fs.pack(raw, buf, 2) == 1  # StaleNeighbours 70 > 63 saturates
    back = [0] * len(raw)
    fs.unpack(buf, back)
    assert back[2:] == [frames.STATE_RUNNING, 0x81, 63, 1, 2, 3, 1]  # rolling counters wrap


def test_pressure_and_quaternion_conversions() -> None:
    hil = frames.hil_bus(2)
    press = TxFrame(next(f for f in hil.frames if f.name == "HilPressureCmd_02"))
    kpa = 1 << 16
    p_max = round(params.P_MAX_PA / 1000)
    assert press.encode([0, 0, 3000 * kpa, (p_max + 500) * kpa, -5 * kpa]) == 2  # both clip
    out = [0] * 5
    press.codec.unpack(press.buf, out)
    assert out[2:] == [3000 * 16, p_max * 16, 0]
    fx = [0] * 5
    press.codec.to_fixed(out, fx)
    assert fx[2:] == [3000 * kpa, p_max * kpa, 0]
    quat = TxFrame(next(f for f in hil.frames if f.name == "HilTipOrientation_01"))
    one = 1 << 30
    assert quat.encode([0, 0, one, -one, one // 2]) == 1  # +1.0 saturates to 1 - 2**-16
    quat.codec.unpack(quat.buf, out)
    assert out[2:] == [65535, -65536, 32768]


def _f32_ref(fx: int, frac_bits: int) -> int:
    return _f32_bits(fx / 2**frac_bits)  # exact double, then IEEE round-to-nearest-even


def test_fixed_to_f32_matches_struct() -> None:
    rng = random.Random(5)
    values = [0, 1, -1, 2**31 - 1, -(2**31), 2**24, 2**24 + 1, 2**25 + 1, 2**25 + 2,
              2**25 + 6, 2**25 - 1, 2**26 - 2, -(2**25 + 2), 3 << 23, (2**24 - 1) << 7]
    for _ in range(20000):
        values.append(rng.choice((-1, 1)) * rng.randrange(1 << rng.randrange(1, 32)))
    for fx in values:
        for frac in (24, 30, 16):
            assert codec.fixed_to_f32(fx, frac) == _f32_ref(fx, frac), (fx, frac)


def _fixed_ref(bits: int, frac_bits: int) -> int:
    x = struct.unpack("<f", struct.pack("<I", bits))[0]
    if math.isnan(x):
        return codec.INT32_MIN if bits >> 31 else codec.INT32_MAX
    if math.isinf(x):
        return codec.INT32_MIN if x < 0 else codec.INT32_MAX
    v = math.floor(Fraction(x) * 2**frac_bits + Fraction(1, 2))
    return max(codec.INT32_MIN, min(codec.INT32_MAX, v))


def test_f32_to_fixed_matches_exact_rounding() -> None:
    rng = random.Random(9)
    patterns = [0, 0x80000000, 0x7F800000, 0xFF800000, 0x7FC00000, 0xFFC00001, 1, 0x00400000,
                0x3F000000, 0xBF000000, 0x4F000000, 0xCF000000, 0x4EFFFFFF, 0x33000000,
                0x33000001, 0xB3000000, 0xB3000001, 0x32FFFFFF]
    for _ in range(20000):
        exp = rng.randrange(90, 170)
        patterns.append((rng.randrange(2) << 31) | (exp << 23) | rng.randrange(1 << 23))
    for bits in patterns:
        assert codec.f32_to_fixed(bits, 24) == _fixed_ref(bits, 24), hex(bits)


def test_fd_round_trip() -> None:
    """Q24 -> float32 frame -> cantools -> float32 -> firmware -> the same Q24 (|p| <= 0.5 m)."""
    db = _db("softarm_fd.dbc")
    bus = frames.arm_bus(N, fd=True)
    tip = next(f for f in bus.frames if f.name == "ModuleTip_05")
    msg = db.get_message_by_frame_id(tip.can_id)
    tx = TxFrame(tip)
    rx = rx_check.RxChecker(bus, frames.module_node(6))
    slot = rx.slot_of(frames.KIND_MODULE_TIP, 5)
    rng = random.Random(3)
    raw = [0] * 5
    fx_back = [0] * 5
    now = 0
    for _ in range(3000):
        fx = [0, 0] + [rng.randint(-(1 << 23), 1 << 23) for _ in range(3)]
        assert tx.encode(fx) == 0
        decoded = msg.decode(bytes(tx.buf))
        assert [decoded[a] for a in ("TipX", "TipY", "TipZ")] == [v / 2**24 for v in fx[2:]]
        again = msg.encode(decoded, strict=True)
        assert again == bytes(tx.buf)
        tip_codec = rx.codecs[slot]
        tip_codec.unpack(again, raw)
        tip_codec.to_fixed(raw, fx_back)
        assert fx_back[2:] == fx[2:]
        now += 10_000
        assert rx.receive(tip.can_id, 16, again, now) == frames.KIND_MODULE_TIP
        tip_codec.to_fixed(rx.raw[slot], fx_back)
        assert fx_back[2:] == fx[2:]
    # an FD tip outside +-0.5 m saturates; a NaN from the bus is rejected by the range check
    assert tx.encode([0, 0, 1 << 24, 0, 0]) == 1
    bad = bytearray(tx.buf)
    bad[2:6] = struct.pack("<I", 0x7FC00000)
    e2e.protect(bad, 16, tip.can_id, e2e.counter_of(bad))
    assert rx.receive(tip.can_id, 16, bad, now + 10_000) == rx_check.REJ_RANGE


# --- the firmware step rules: no containers, no floats in pack/unpack/receive paths ----------

STEP_FUNCTIONS = [
    codec.round_shift, codec.msb_index, codec.fixed_to_f32, codec.f32_to_fixed,
    codec._put_bits, codec._get_bits, codec.FrameCodec._clear, codec.FrameCodec._put_int,
    codec.FrameCodec._put_fixed_as_f32, codec.FrameCodec.encode, codec.FrameCodec.pack,
    codec.FrameCodec.unpack, codec.FrameCodec.in_range, codec.FrameCodec.to_fixed,
    codec.TxFrame.encode, codec.TxFrame.pack, e2e.crc8_update, e2e.crc8_sae_j1850,
    e2e.p01_crc, e2e.next_counter, e2e.protect, e2e.crc_ok, e2e.counter_of,
    rx_check.RxChecker.receive, rx_check.RxChecker._reject, rx_check.RxChecker.fresh,
    rx_check.RxChecker.age_us, rx_check.RxChecker.rejected,
]
FORBIDDEN = (ast.List, ast.Tuple, ast.Dict, ast.Set, ast.ListComp, ast.DictComp, ast.SetComp,
             ast.GeneratorExp, ast.Lambda, ast.JoinedStr)


@pytest.mark.parametrize("func", STEP_FUNCTIONS, ids=lambda f: f.__qualname__)
def test_step_functions_allocate_nothing_and_use_no_floats(func: object) -> None:
    tree = ast.parse(textwrap.dedent(inspect.getsource(func)))
    body = tree.body[0]
    for node in ast.walk(body):
        if node is body.args or isinstance(node, ast.arguments):
            continue
        assert not isinstance(node, FORBIDDEN), f"{func.__qualname__}: {type(node).__name__}"
        assert not (isinstance(node, ast.Constant) and isinstance(node.value, float))
        assert not (isinstance(node, ast.BinOp) and isinstance(node.op, ast.Div))
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name):
            assert node.func.id not in ("float", "list", "dict", "tuple", "bytearray",
                                        "bytes", "range", "round", "abs", "max", "min")
