"""The plant's side of the HIL I/O channel: pressure commands in, sensor frames out.

On a real arm these are each module's own DAC (valves) and ADC (pose sensor, IMU); in the
simulator they travel on a second channel (dbc/hil_io.dbc) so that the firmware reads its
sensors through the same receive checks as every other frame.
"""

from __future__ import annotations

import numpy as np

from firmware import frames, params
from firmware.codec import TxFrame
from firmware.rx_check import RxChecker
from host.nodes.packing import frame_by_name, quaternion_xyz, to_q24, to_q30
from host.plant.sensors import SensorReadings

KPA_Q16 = float(1 << 16)


class PlantIO:
    """Decodes pressure commands and encodes sensor readings for N modules."""

    def __init__(self, modules: int) -> None:
        bus = frames.hil_bus(modules)
        self.modules = modules
        self.rx = RxChecker(bus, frames.PLANT)
        self.slots = [self.rx.slot_of(frames.KIND_HIL_PRESSURE_CMD, i)
                      for i in range(1, modules + 1)]
        self.pos = [frame_by_name(bus, f"HilTipPosition_{i:02d}") for i in range(1, modules + 1)]
        self.rot = [frame_by_name(bus, f"HilTipOrientation_{i:02d}")
                    for i in range(1, modules + 1)]
        self.grav = [frame_by_name(bus, f"HilGravity_{i:02d}") for i in range(1, modules + 1)]
        self.pressure_cmd_pa = np.full((modules, 3), params.P_BIAS_PA)
        self._fx = [0] * 5

    def on_frame(self, can_id: int, dlc: int, data: bytes | bytearray, now_us: int) -> int:
        """A frame from a module; an accepted pressure command updates pressure_cmd_pa."""
        code = self.rx.receive(can_id, dlc, data, now_us)
        if code == frames.KIND_HIL_PRESSURE_CMD:
            slot = self.rx.last_slot
            self.rx.codecs[slot].to_fixed(self.rx.raw[slot], self._fx)
            module = self.rx.slot_module[slot]
            self.pressure_cmd_pa[module - 1] = np.array(self._fx[2:5]) / KPA_Q16 * 1e3
        return code

    def pose_frames(self, readings: SensorReadings) -> list[TxFrame]:
        """Pack every module's relative tip pose (position + orientation, same counter)."""
        out: list[TxFrame] = []
        fx = self._fx
        for i in range(self.modules):
            fx[2:5] = to_q24(readings.module_pos[i])
            self.pos[i].encode(fx)
            fx[2:5] = to_q30(quaternion_xyz(readings.module_rot[i]))
            self.rot[i].encode(fx)
            out.append(self.pos[i])
            out.append(self.rot[i])
        return out

    def gravity_frames(self, readings: SensorReadings) -> list[TxFrame]:
        """Pack every module's base IMU gravity vector [m/s^2]."""
        fx = self._fx
        for i in range(self.modules):
            fx[2:5] = to_q24(readings.imu_gravity[i])
            self.grav[i].encode(fx)
        return list(self.grav)

    def resized(self, modules: int) -> PlantIO:
        """This channel end for an arm of ``modules`` modules (a run-time topology change):
        the kept modules' last pressure commands, received data and sensor frames (their
        alive counters) carry on; added modules start at the bias pressure."""
        new = PlantIO(modules)
        new.rx.carry_from(self.rx)
        keep = min(modules, self.modules)
        new.pressure_cmd_pa[:keep] = self.pressure_cmd_pa[:keep]
        new.pos[:keep] = self.pos[:keep]
        new.rot[:keep] = self.rot[:keep]
        new.grav[:keep] = self.grav[:keep]
        return new
