"""The plant's side of the HIL I/O channel in C (hil_sim/c/plant_io.c), a drop-in for
:class:`host.nodes.plant_io.PlantIO` in the closed loop with the C firmware.

``CPlantIO(modules)`` builds a Python PlantIO and copies it into a ``struct plant_io``: the
frames' codecs (const, hil_sim/cimage.py), their alive counters and the pressure commands'
receive checker. From then on the C packs every module's sensor frames in one call per plant
step and checks and decodes the pressure commands, bit for bit as PlantIO
(tests/test_cplant_io.py). ``pose_frames`` and ``gravity_frames`` return the frames as views
of the C's buffers (``can_id``, ``buf``), valid until the next call.
"""

from __future__ import annotations

from array import array
from dataclasses import dataclass
from typing import Any

import numpy as np

from hil_sim import cfirmware
from hil_sim.cimage import CheckerImage, Image
from host.nodes.plant_io import PlantIO
from host.plant.sensors import SensorReadings

U32 = 0xFFFFFFFF


@dataclass(frozen=True)
class CFrame:
    """A frame the C packed: its 11-bit ID and its bytes (a view of the C buffer)."""

    can_id: int
    buf: Any

    @property
    def length(self) -> int:
        """The frame's length [bytes] (its buffer's)."""
        return len(self.buf)


class CPlantIO:
    """PlantIO's pressure decoding and sensor-frame packing in C (see the module docstring)."""

    def __init__(self, modules: int, core: tuple[Any, Any] | None = None,
                 python: PlantIO | None = None) -> None:
        """``python``: the PlantIO whose state the C starts from (default a fresh one)."""
        lib, ffi = core if core is not None else cfirmware.load()
        if not 1 <= modules <= lib.PLANT_IO_MODULES_MAX:
            raise ValueError(f"modules: must be in 1..{lib.PLANT_IO_MODULES_MAX}, got {modules!r}")
        self._lib = lib
        self._ffi = ffi
        self.modules = modules
        python = python if python is not None else PlantIO(modules)
        if python.modules != modules:
            raise ValueError(f"python: a PlantIO of {python.modules} modules, not {modules}")
        io = ffi.new("struct plant_io *")
        self._io = io
        io.modules = modules
        image = Image((lib, ffi), ffi.addressof(io, "store"))
        self.rx: CheckerImage = image.checker("plant_rx", python.rx, ffi.addressof(io, "rx"))
        self._frames: dict[str, list[CFrame]] = {}
        for name in ("pos", "rot", "grav"):
            views = []
            for i, tx in enumerate(getattr(python, name)):
                c = getattr(io, name)[i]
                c.codec = image.codec(tx.codec)
                c.can_id = tx.can_id
                c.counter = tx.counter
                views.append(CFrame(tx.can_id, ffi.buffer(c.buf, tx.length)))
            self._frames[name] = views
        self._pose = [f for pair in zip(self._frames["pos"], self._frames["rot"], strict=True)
                      for f in pair]
        self._image = image
        #: each module's last accepted pressure command [Pa] (N, 3): a view of the C's
        self.pressure_cmd_pa = np.frombuffer(ffi.buffer(io.pressure_cmd_pa),
                                             dtype=np.float64).reshape(-1, 3)[:modules]
        self.pressure_cmd_pa[:] = python.pressure_cmd_pa

    def as_python(self) -> PlantIO:
        """A PlantIO holding this channel end's state: the pressure commands' receive
        checker, the last commands, the sensor frames' alive counters."""
        python = PlantIO(self.modules)
        for name, value in self.rx.state().items():
            setattr(python.rx, name, array("L", value) if name == "slot_seq" else value)
        python.pressure_cmd_pa[:] = self.pressure_cmd_pa
        for name in ("pos", "rot", "grav"):
            for i, tx in enumerate(getattr(python, name)):
                tx.counter = int(getattr(self._io, name)[i].counter)
        return python

    def resized(self, modules: int) -> CPlantIO:
        """This channel end for an arm of ``modules`` modules (PlantIO.resized: the kept
        modules' commands, received data and frame counters carry on; added ones start at
        the bias pressure), a new C object."""
        return CPlantIO(modules, (self._lib, self._ffi), self.as_python().resized(modules))

    def on_frame(self, can_id: int, dlc: int, data: bytes | bytearray, now_us: int) -> int:
        """A frame from a module (PlantIO.on_frame); its receive check code."""
        return self._lib.plant_io_on_frame(self._io, can_id & U32, dlc,
                                           self._ffi.from_buffer("uint8_t[]", data), len(data),
                                           now_us & U32)

    def _doubles(self, values: np.ndarray, shape: tuple[int, ...]) -> Any:
        array = np.ascontiguousarray(values, dtype=np.float64)
        if array.shape != shape:
            raise ValueError(f"readings: expected shape {shape}, got {array.shape}")
        return self._ffi.from_buffer("double[]", array)

    def _check(self, status: int, what: str) -> None:
        if status != 0:
            raise ValueError(f"{what} of module {-status}: not finite, cannot be packed")

    def pose_frames(self, readings: SensorReadings) -> list[CFrame]:
        """Pack every module's relative tip pose (position, orientation), PlantIO's order."""
        n = self.modules
        status = self._lib.plant_io_pose_frames(
            self._io, self._doubles(readings.module_pos, (n, 3)),
            self._doubles(readings.module_rot, (n, 3, 3)))
        self._check(status, "module_pos / module_rot")
        return self._pose

    def gravity_frames(self, readings: SensorReadings) -> list[CFrame]:
        """Pack every module's base IMU gravity vector [m/s^2]."""
        status = self._lib.plant_io_gravity_frames(
            self._io, self._doubles(readings.imu_gravity, (self.modules, 3)))
        self._check(status, "imu_gravity")
        return self._frames["grav"]

    def pose_to_nodes(self, readings: SensorReadings, nodes: Any, clocks: Any,
                      now_ns: int) -> None:
        """Pack every module's pose frames (:meth:`pose_frames`) and hand module i's two,
        position first, to the C node ``nodes[i]`` at its clock (a cdata ``struct module_node
        *[]`` and ``struct hil_clocks *``) at global time ``now_ns`` [ns], in C
        (hil_sim/c/hil_link.c)."""
        n = self.modules
        status = self._lib.hil_link_pose_to_nodes(
            self._io, self._doubles(readings.module_pos, (n, 3)),
            self._doubles(readings.module_rot, (n, 3, 3)), nodes, clocks, now_ns)
        self._check(status, "module_pos / module_rot")

    def gravity_to_nodes(self, readings: SensorReadings, nodes: Any, clocks: Any,
                         now_ns: int) -> None:
        """The same for every module's gravity frame (:meth:`gravity_frames`)."""
        status = self._lib.hil_link_gravity_to_nodes(
            self._io, self._doubles(readings.imu_gravity, (self.modules, 3)), nodes, clocks,
            now_ns)
        self._check(status, "imu_gravity")

    @property
    def ffi(self) -> Any:
        """The cffi FFI of the C core this object uses."""
        return self._ffi

    @property
    def c_plant_io(self) -> Any:
        """The ``struct plant_io *`` this object drives."""
        return self._io

    def counters(self) -> dict[str, list[int]]:
        """The alive counters of the last frames packed, by frame kind (pos, rot, grav)."""
        return {name: [int(getattr(self._io, name)[i].counter) for i in range(self.modules)]
                for name in ("pos", "rot", "grav")}
