"""A still arm's inputs for one node under test: the host's START commands and the module's
own sensor frames (pose and gravity, as the plant's channel end sends them), shared by the
node tests that drive a node by hand."""

from __future__ import annotations

import numpy as np

from host.nodes.commander import HostCommander
from host.nodes.plant_io import PlantIO
from host.plant.sensors import SensorReadings
from host.reference.kinematics import position, rotation


def still_arm_inputs(n: int, index: int) -> tuple[HostCommander, list[tuple[int, bytes]]]:
    """(a HostCommander set to START, module ``index``'s sensor frames (CAN ID, data)) of an
    n-module arm held still at k = 0.4 1/m, phi = 0.3 rad, s = 0.205 m, hanging (+9.81 m/s^2
    along z), its tracker at (0, 0, 0.6) m."""
    q = np.tile([0.4, 0.3, 0.205], (n, 1))
    r = SensorReadings(0.0, rotation(q), position(q), np.tile([0.0, 0.0, 9.81], (n, 1)),
                       np.eye(3), np.array([0.0, 0.0, 0.6]), 0.0, True, True, True,
                       np.zeros((n, 3)), False)
    io, host = PlantIO(n), HostCommander(n)
    host.set(mode="start")
    sensors = [(f.can_id, bytes(f.buf)) for f in io.pose_frames(r) + io.gravity_frames(r)
               if f.can_id & 0xFF == index]
    return host, sensors
