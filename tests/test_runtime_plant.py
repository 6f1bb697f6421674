"""The wall-clock plant (hil_sim/runtime/plant_process.py) steps with the kernel its run
names: ``softarm launch --plant-kernel`` (or the scenario's plant_kernel) reaches it."""

from __future__ import annotations

import can
import pytest

from hil_sim.closed_loop import LoopConfig
from hil_sim.runtime.launch import LaunchOptions, plant_options
from hil_sim.runtime.plant_process import PlantOptions, PlantRuntime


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
