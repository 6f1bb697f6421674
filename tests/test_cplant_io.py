"""The plant's side of the HIL channel in C (hil_sim/cplant_io.py, hil_sim/c/plant_io.c)
against host/nodes/plant_io.py's PlantIO: the same frame bytes for every module's pose and
gravity frames at random, near-pi and out-of-range readings, the same receive codes, pressure
commands and checker state for good and damaged pressure frames, and the quaternion of
host/nodes/packing.py bit for bit."""

from __future__ import annotations

import os
import random
from dataclasses import dataclass

import numpy as np
import pytest

from firmware import frames
from firmware.codec import TxFrame
from hil_sim import cfirmware
from host.nodes.packing import frame_by_name, quaternion_xyz
from host.nodes.plant_io import PlantIO


@pytest.fixture(scope="module")
def core():
    try:
        return cfirmware.load()
    except cfirmware.CBuildError as exc:
        if os.environ.get("CI") == "true":
            pytest.fail(f"CI=true: the C firmware must build: {exc}")
        pytest.skip(str(exc))


def _rotation(rng: np.random.Generator, angle: float | None = None) -> np.ndarray:
    """A rotation about a random axis by ``angle`` (random if None), Rodrigues' formula."""
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    a = rng.uniform(-np.pi, np.pi) if angle is None else angle
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(a) * k + (1 - np.cos(a)) * k @ k


@dataclass
class Readings:
    module_pos: np.ndarray
    module_rot: np.ndarray
    imu_gravity: np.ndarray


def _readings(rng: np.random.Generator, n: int, scale: float = 0.3) -> Readings:
    angles = [None, np.pi, np.pi - 1e-4, 1e-9, 0.0]
    rot = np.array([_rotation(rng, angles[int(rng.integers(len(angles)))]) for _ in range(n)])
    return Readings(rng.normal(scale=scale, size=(n, 3)), rot, rng.normal(scale=9.81, size=(n, 3)))


def test_c_quaternion_is_the_python_bit_for_bit(core) -> None:
    lib, ffi = core
    rng = np.random.default_rng(7)
    out = ffi.new("double[3]")
    checked = 0
    for angle in [None] * 20000 + [np.pi, np.pi - 1e-6, -np.pi + 1e-9, 0.0, 1e-12] * 400:
        rot = _rotation(rng, angle)
        lib.plant_io_quaternion_xyz(ffi.from_buffer("double[]", np.ascontiguousarray(rot)), out)
        assert tuple(out) == quaternion_xyz(rot), rot
        checked += 1
    assert checked == 22000


def test_quaternion_is_the_rotations_with_w_at_least_zero() -> None:
    rng = np.random.default_rng(3)
    for angle in [None] * 200 + [np.pi, np.pi - 1e-7, 1e-9]:
        rot = _rotation(rng, angle)
        x, y, z = quaternion_xyz(rot)
        w = np.sqrt(max(0.0, 1.0 - x * x - y * y - z * z))
        v = np.array([x, y, z])
        back = (w * w - v @ v) * np.eye(3) + 2 * np.outer(v, v) + 2 * w * np.array(
            [[0, -z, y], [z, 0, -x], [-y, x, 0]])
        assert np.allclose(back, rot, atol=1e-7)


@pytest.mark.parametrize("modules", [1, 3, 16, 64])
def test_pose_and_gravity_frames_are_plant_ios(core, modules: int) -> None:
    from hil_sim.cplant_io import CPlantIO

    rng = np.random.default_rng(modules)
    python, c = PlantIO(modules), CPlantIO(modules, core)
    for step in range(60):
        scale = 0.3 if step % 10 else 1e4  # every tenth beyond the signals' range: saturated
        r = _readings(rng, modules, scale)
        want = [(f.can_id, bytes(f.buf)) for f in python.pose_frames(r)]
        assert [(f.can_id, bytes(f.buf)) for f in c.pose_frames(r)] == want, step
        if step % 3 == 0:
            want = [(f.can_id, bytes(f.buf)) for f in python.gravity_frames(r)]
            assert [(f.can_id, bytes(f.buf)) for f in c.gravity_frames(r)] == want, step
    assert c.counters()["pos"] == [f.counter for f in python.pos]


def test_non_finite_readings_stop_with_the_module_named(core) -> None:
    from hil_sim.cplant_io import CPlantIO

    rng = np.random.default_rng(1)
    c = CPlantIO(3, core)
    r = _readings(rng, 3)
    r.module_pos[1, 2] = np.nan
    with pytest.raises(ValueError, match="module 2: not finite"):
        c.pose_frames(r)
    r = _readings(rng, 3)
    r.imu_gravity[2, 0] = np.inf
    with pytest.raises(ValueError, match="imu_gravity of module 3"):
        c.gravity_frames(r)
    with pytest.raises(ValueError, match="shape"):
        c.pose_frames(_readings(rng, 2))
    with pytest.raises(ValueError, match="modules"):
        CPlantIO(65, core)


def test_pressure_commands_are_checked_and_decoded_as_plant_io(core) -> None:
    from hil_sim.cplant_io import CPlantIO

    modules = 4
    bus = frames.hil_bus(modules)
    python, c = PlantIO(modules), CPlantIO(modules, core)
    tx = [frame_by_name(bus, f"HilPressureCmd_{i:02d}") for i in range(1, modules + 1)]
    other = TxFrame(next(f for f in bus.frames if f.name == "HilTipPosition_01"))
    rnd = random.Random(5)
    codes = set()
    for step in range(3000):
        now_us = 1000 * step
        i = rnd.randrange(modules)
        frame = tx[i]
        if rnd.random() < 0.9:
            frame.encode([0, 0, *(rnd.randrange(0, 1 << 26) for _ in range(3))])
        data = bytearray(frame.buf)
        can_id, dlc = frame.can_id, frame.length
        damage = rnd.random()
        if damage < 0.05:
            data[rnd.randrange(len(data))] ^= 1 << rnd.randrange(8)
        elif damage < 0.07:
            dlc -= 1
        elif damage < 0.09:
            other.encode([0, 0, 1, 2, 3])
            can_id, data = other.can_id, bytearray(other.buf)
        elif damage < 0.1:
            can_id = 0x7FF
        want = python.on_frame(can_id, dlc, bytes(data), now_us)
        assert c.on_frame(can_id, dlc, bytes(data), now_us) == want, step
        codes.add(want)
        assert np.array_equal(c.pressure_cmd_pa, python.pressure_cmd_pa), step
    assert not c.rx.differences(python.rx)
    assert {frames.KIND_HIL_PRESSURE_CMD, -1, -3, -4, -6} <= codes, codes


def test_a_resized_channel_end_carries_on_as_plant_io(core) -> None:
    """4 -> 5 -> 3 modules, pressure commands and sensor frames before and after each resize:
    CPlantIO.resized keeps what PlantIO.resized keeps (the kept modules' commands, received
    data and alive counters; an added module at the bias), the same frames, codes and state."""
    from hil_sim.cplant_io import CPlantIO

    rng = np.random.default_rng(9)
    rnd = random.Random(9)
    python, c = PlantIO(4), CPlantIO(4, core)
    now_us = 0
    for modules in (4, 5, 3):
        if modules != python.modules:
            python, c = python.resized(modules), c.resized(modules)
            assert np.array_equal(c.pressure_cmd_pa, python.pressure_cmd_pa)
            assert not c.rx.differences(python.rx)
            assert c.counters()["rot"] == [f.counter for f in python.rot]
        tx = [frame_by_name(frames.hil_bus(modules), f"HilPressureCmd_{i:02d}")
              for i in range(1, modules + 1)]
        for step in range(200):
            now_us += 1000
            frame = tx[rnd.randrange(modules)]
            frame.encode([0, 0, *(rnd.randrange(0, 1 << 26) for _ in range(3))])
            data = bytes(frame.buf)
            want = python.on_frame(frame.can_id, frame.length, data, now_us)
            assert c.on_frame(frame.can_id, frame.length, data, now_us) == want
            if step % 7 == 0:
                r = _readings(rng, modules)
                want_frames = [(f.can_id, bytes(f.buf)) for f in python.pose_frames(r)]
                assert [(f.can_id, bytes(f.buf)) for f in c.pose_frames(r)] == want_frames
        assert np.array_equal(c.pressure_cmd_pa, python.pressure_cmd_pa)
        assert not c.rx.differences(python.rx) and python.rx.accepted > 0
    assert c.modules == 3 and len(c.pose_frames(_readings(rng, 3))) == 6
