"""The paper's centralized baseline (hil_sim/c/central_controller.c) on a core: one controller
computing the kinematic law over the whole arm's 3 x 3N Jacobian and eq. (14) for all N
modules, measured in instructions per call as the module firmware is (hil_sim/cortexm/replay).

The image: the controller's config and state for N modules as initialised data (the arm
bent as a uniform planar arc of 0.5 rad in total, the target the tip of the 1-rad arc the
distributed runs of hil_sim/cortexm/workload.py reach; gain 10 1/s, lambda 0.02, the agents'
period, rate limits and box; every module's DynamicConfig), the dynamic step's inputs (the
commanded q is the kinematic state's, the measured strains those of q, gravity 9.81 m/s^2
along each module's axis), and every module's local tip pose, from which the central computer
measures q as each module does (cc_ik_q24), so that both sides count the same work.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from firmware import params
from firmware.agent import AgentConfig
from firmware.dynamic_control import DynamicConfig
from hil_sim import cfirmware
from hil_sim.cortexm import image, toolchain
from host.reference import kinematics

SOURCE = cfirmware.PORT_DIR / "central_controller.c"
GAIN_PER_S = 10.0
DAMPING = 0.02
Q24 = 1 << 24
Q30 = 1 << 30
ENTRY_POINTS = ("central_kinematic_step", "central_dynamic_step", "central_kin_cfg",
                "central_kin", "central_dyn_cfg", "central_dyn", "central_u_meas",
                "central_g_base", "cc_ik_q24", "cc_strain_q24", "central_pose_p",
                "central_pose_r", "central_q_meas")


def _arc(n: int, bend_rad: float, phi_rad: float = 0.4) -> np.ndarray:
    s = params.MODULE_LENGTH_M
    return np.tile([bend_rad / (n * s), phi_rad, s], (n, 1))


def _fixed(values: np.ndarray) -> list[int]:
    return [round(v * Q24) for v in np.ravel(values)]


def kinematic_config(ffi: Any, n: int, gain_per_s: float = GAIN_PER_S,
                     damping: float = DAMPING) -> Any:
    """The baseline law's config for N modules (``modules`` as given, even out of range): the
    agents' period, rate limits and box (AgentConfig's defaults: 100 Hz, (10 1/(m s),
    10 rad/s, 0.2 m/s), |k| <= 8 1/m, s in [0.7 L, 1.3 L]), gain K [1/s], damping lambda."""
    agent = AgentConfig(modules=max(1, min(n, 64)), index=max(1, min(n, 64)))
    cfg = ffi.new("struct central_kinematic_config *")
    cfg.modules = n
    cfg.dt_q24 = agent.dt_q24
    cfg.gain_q24 = round(gain_per_s * Q24)
    cfg.lam_sq_q30 = round(damping * damping * Q30)
    cfg.rate_max_q24 = list(agent.rate_max_q24)
    cfg.k_max_q24 = agent.k_max_q24
    cfg.s_min_q24 = agent.s_min_q24
    cfg.s_max_q24 = agent.s_max_q24
    return cfg


def write_image(n: int, path: Path) -> Path:
    """The C source of the baseline's image for N modules."""
    lib, ffi = cfirmware.load()
    kcfg = kinematic_config(ffi, n)
    kst = ffi.new("struct central_kinematic_state *")
    start = _arc(n, 0.5)
    kst.q[0:3 * n] = _fixed(start)
    kst.target = _fixed(kinematics.tip_position(_arc(n, 1.0)))
    dcfg = ffi.new("struct central_dynamic_config *")
    dcfg.modules = n
    for i in range(n):
        cfirmware.copy_to_c(ffi, dcfg.module[i], DynamicConfig(modules=n, index=i + 1))
    dst = ffi.new("struct central_dynamic_state *")
    u_meas = ffi.new("int32_t[3]")
    strains: list[int] = []
    for i in range(n):
        lib.cc_strain_q24(*kst.q[3 * i:3 * i + 3], dcfg.module[i].inv_length_q24, u_meas)
        strains += list(u_meas)
    gravity = [0, 0, round(9.81 * Q24)] * n
    pose_p = [round(v * Q24) for v in np.ravel(kinematics.position(start))]
    pose_r = [round(v * Q30) for v in np.ravel(kinematics.rotation(start))]
    arrays = "\n".join(
        f"int32_t {name}[{len(values)}] = {{{', '.join(map(str, values))}}};"
        for name, values in (("central_u_meas", strains), ("central_g_base", gravity),
                             ("central_pose_p", pose_p), ("central_pose_r", pose_r),
                             ("central_q_meas", [0] * 3 * n)))
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(image.c_source(
        ffi, [("central_kin_cfg", kcfg, True), ("central_kin", kst, False),
              ("central_dyn_cfg", dcfg, True), ("central_dyn", dst, False)],
        includes=("central_controller.h",), preamble=arrays))
    return path


@dataclass(frozen=True)
class BaselineCost:
    """Instructions of one kinematic step and one dynamic step (means of ``steps``) of the
    centralized controller for N modules, of measuring the N modules once (each module's pose
    to q and strains: cc_ik_q24 and cc_strain_q24, what each module firmware does in its
    dynamic task), and the image's sizes."""

    modules: int
    kinematic: float
    dynamic: float
    measurement: int
    flash: int
    ram: int

    @property
    def per_period(self) -> float:
        """One 100 Hz period: one kinematic step, ten dynamic steps and ten measurements."""
        return self.kinematic + 10 * (self.dynamic + self.measurement)


def measure(n: int, key: str, folder: Path, steps: int = 5) -> BaselineCost:
    """Run ``steps`` kinematic and dynamic steps of the baseline for N modules on TARGETS[key]
    (each returning CENTRAL_OK, else RuntimeError)."""
    from hil_sim.cortexm.emulator import Emulator  # unicorn: only where a core runs
    elf = toolchain.link(key, write_image(n, folder / f"central_{n}.c"), ENTRY_POINTS,
                         extra=(SOURCE,))
    emu = Emulator(elf, key)
    sym = emu.address
    kinematic = dynamic = 0
    for _ in range(steps):
        if emu.call("central_kinematic_step", sym("central_kin_cfg"), sym("central_kin")) != 0:
            raise RuntimeError(f"central_kinematic_step refused N = {n}")
        kinematic += emu.instructions
        if emu.call("central_dynamic_step", sym("central_dyn_cfg"), sym("central_dyn"),
                    sym("central_kin"), sym("central_u_meas"), sym("central_g_base")) != 0:
            raise RuntimeError(f"central_dynamic_step refused N = {n}")
        dynamic += emu.instructions
    measurement = 0
    inv_length = round(Q24 / params.MODULE_LENGTH_M)
    start = _fixed(_arc(n, 0.5))
    for i in range(n):
        q_meas = sym("central_q_meas") + 12 * i
        emu.call("cc_ik_q24", sym("central_pose_p") + 12 * i, sym("central_pose_r") + 36 * i,
                 start[3 * i + 1], q_meas)
        measurement += emu.instructions
        k, phi, s = (int.from_bytes(emu.uc.mem_read(q_meas + 4 * c, 4), "little", signed=True)
                     for c in range(3))
        emu.call("cc_strain_q24", k, phi, s, inv_length, sym("central_u_meas") + 12 * i)
        measurement += emu.instructions
    sizes = toolchain.section_sizes(elf)
    return BaselineCost(n, kinematic / steps, dynamic / steps, measurement,
                        sizes[".text"] + sizes[".rodata"], sizes[".data"] + sizes[".bss"])
