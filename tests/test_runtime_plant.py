"""The wall-clock plant (hil_sim/runtime/plant_process.py) steps with the kernel its run
names: ``softarm launch --plant-kernel`` (or the scenario's plant_kernel) reaches it; with
the C kernel its end of the HIL channel is C too (CPlantIO, bit for bit PlantIO) and sends
the frames PlantIO's sends."""

from __future__ import annotations

import can
import numpy as np
import pytest

from firmware import frames
from hil_sim.closed_loop import LoopConfig
from hil_sim.cplant_io import CPlantIO
from hil_sim.runtime.launch import LaunchOptions, plant_options
from hil_sim.runtime.plant_process import PlantOptions, PlantRuntime, channel_end
from host.nodes.packing import frame_by_name
from host.nodes.plant_io import PlantIO


@pytest.mark.parametrize("kernel", ["numpy", "c"])
def test_the_wall_clock_plant_steps_with_the_kernel_of_its_run(kernel: str) -> None:
    opts = plant_options(LoopConfig(plant_kernel=kernel), LaunchOptions())
    assert opts.kernel == kernel
    arm = can.Bus(interface="virtual", channel=f"plant-kernel-arm-{kernel}")
    hil = can.Bus(interface="virtual", channel=f"plant-kernel-hil-{kernel}")
    try:
        runtime = PlantRuntime(opts, arm, [hil])
        assert runtime.plant.kernel == kernel
        assert (runtime.plant._period is not None) == (kernel == "c")
    finally:
        arm.shutdown()
        hil.shutdown()


def test_an_unknown_kernel_is_named() -> None:
    with pytest.raises(ValueError, match=r"kernel.*'rust'"):
        PlantOptions(modules=3, kernel="rust").check()


def test_the_c_kernel_takes_the_c_channel_end() -> None:
    fixed = PlantOptions(modules=3, kernel="c")
    assert isinstance(channel_end(fixed, "c"), CPlantIO)
    assert isinstance(channel_end(fixed, "numpy"), PlantIO)  # the kernel that runs decides
    growing = PlantOptions(modules=3, max_modules=4, kernel="c")
    assert isinstance(channel_end(growing, "c"), CPlantIO)  # it resizes as PlantIO does


def test_the_c_channel_end_sends_what_plantio_sends(monkeypatch: pytest.MonkeyPatch) -> None:
    """Two C-kernel plants, one with PlantIO forced: the same pressure frames in, the same
    sensor frames out, step by step."""
    sent: dict[str, list[tuple[int, bytes]]] = {}
    commands = [can.Message(arbitration_id=cid, is_extended_id=False, data=data)
                for cid, data in _pressure_frames()]
    for name in ("c", "python"):
        if name == "python":
            monkeypatch.setattr("hil_sim.runtime.plant_process.channel_end",
                                lambda opts, kernel: PlantIO(opts.modules))
        arm = can.Bus(interface="local", channel=f"end-arm-{name}")
        hil = can.Bus(interface="local", channel=f"end-hil-{name}")
        tap = can.Bus(interface="local", channel=f"end-hil-{name}")
        try:
            runtime = PlantRuntime(PlantOptions(modules=3, kernel="c"), arm, [hil])
            assert isinstance(runtime.io, CPlantIO if name == "c" else PlantIO)
            for k in range(30):
                runtime.handle("hil", commands[k % len(commands)])
                runtime._step(0)
            frames_out = []
            while (msg := tap.recv(0.0)) is not None:
                frames_out.append((msg.arbitration_id, bytes(msg.data)))
            sent[name] = frames_out
            np.testing.assert_array_equal(runtime.io.pressure_cmd_pa[0], [4.2e6, 3.9e6, 4.0e6])
        finally:
            for bus in (arm, hil, tap):
                bus.shutdown()
    assert len(sent["c"]) == 30 * 6 + 3 * 3 and sent["c"] == sent["python"]


def _pressure_frames() -> list[tuple[int, bytes]]:
    """Module 1's pressure command frames (4.2, 3.9, 4.0 MPa, kPa in Q16) with rolling alive
    counters, as a module's firmware packs them."""
    frame = frame_by_name(frames.hil_bus(3), "HilPressureCmd_01")
    out = []
    for _ in range(4):
        frame.encode([0, 0, *(round(kpa * (1 << 16)) for kpa in (4200, 3900, 4000))])
        out.append((frame.can_id, bytes(frame.buf)))
    return out
