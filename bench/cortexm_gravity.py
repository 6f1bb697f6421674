"""Instructions and stack of the gravity law's C steps on the emulated cores (issue 18).

    python3 bench/cortexm_gravity.py
    python3 bench/cortexm_gravity.py --modules 16 --index 1 --core m0plus

Links firmware/c/gravity_load.c's gravity_feedforward and gravity_control.c's grav_step into
an image (hil_sim/cortexm/image.py, toolchain.py: -Os, the strict warning set) with an arm of
N equal modules bent by 0.5-4 1/m in random planes (seeded by N), the own strain (2, -1) 1/m,
eps 0.05 and gravity straight down, runs them on unicorn (hil_sim/cortexm/emulator.py) and
prints the instructions of one feed-forward (a kinematic-period item, O(N)) and of the third
of three consecutive steps (the 1 kHz item), the deepest stack of each and the image's .text.
Instructions, not cycles: the table's clocks (48 MHz M0+, 168 MHz M4F) give a floor on time.
Neither function is in the node yet, so neither is in bench/cortexm_table.py's table.
"""

from __future__ import annotations

import argparse
import math
import random
import sys
import tempfile
from pathlib import Path

from firmware import gravity_control, gravity_load, params
from hil_sim import cfirmware
from hil_sim.cortexm import image, toolchain

Q24 = 1 << 24
#: (modules, index) of the default table: the base (the longest distal recursion), the tip
#: (the longest gravity chain) and a middle module
DEFAULT_ARMS = ((8, 1), (8, 8), (16, 1), (16, 16), (64, 1), (64, 32), (64, 64))
KEEP = ("gravity_feedforward", "grav_step", "gl_cfg", "gl_st", "g_cfg", "g_st", "gl_tips",
        "gl_u", "gl_g0")


def arm_tips(modules: int) -> list[int]:
    """Local tips (Q24 m, 3N) of N modules of rest length, k in 0.5..4 1/m, any plane."""
    r = random.Random(modules)
    length = params.MODULE_LENGTH_M
    out: list[int] = []
    for _ in range(modules):
        k, phi = r.uniform(0.5, 4.0), r.uniform(-math.pi, math.pi)
        t = k * length
        chord_xy = length * (1.0 - math.cos(t)) / t
        out += [round(math.sin(phi) * chord_xy * Q24), round(-math.cos(phi) * chord_xy * Q24),
                round(length * math.sin(t) / t * Q24)]
    return out


def measure(modules: int, index: int, key: str, folder: Path) -> str:
    """One line: the feed-forward's and the step's instructions and stack on TARGETS[key]."""
    from hil_sim.cortexm.emulator import Emulator  # unicorn: only where a core runs

    lib, ffi = cfirmware.load()
    cfg = ffi.new("struct gravity_load_config *")
    cfirmware.copy_to_c(ffi, cfg, gravity_load.GravityLoadConfig(modules=modules, index=index))
    gcfg = ffi.new("struct gravity_config *")
    cfirmware.copy_to_c(ffi, gcfg, gravity_control.GravityConfig())
    tips = arm_tips(modules)
    preamble = (f"int32_t gl_tips[{3 * modules}] = {{{', '.join(map(str, tips))}}};\n"
                f"int32_t gl_u[3] = {{{2 * Q24}, {-Q24}, {round(0.05 * Q24)}}};\n"
                f"int32_t gl_g0[3] = {{0, 0, {round(-params.GRAVITY_M_S2 * Q24)}}};\n")
    source = image.c_source(
        ffi, [("gl_cfg", cfg, True), ("gl_st", ffi.new("struct gravity_load_state *"), False),
              ("g_cfg", gcfg, True), ("g_st", ffi.new("struct gravity_state *"), False)],
        includes=("gravity_load.h", "gravity_control.h"), preamble=preamble)
    path = folder / f"gravity_{key}_{modules}_{index}.c"
    path.write_text(source)
    elf = toolchain.link(key, path, KEEP)
    emu = Emulator(elf, key)
    a = emu.address
    rc = emu.call("gravity_feedforward", a("gl_cfg"), a("gl_st"), a("gl_tips"), a("gl_u"),
                  a("gl_g0"))
    if rc != 0:
        raise RuntimeError(f"gravity_feedforward returned {rc} for N = {modules}")
    feedforward, ff_stack = emu.instructions, emu.stack_bytes
    gmat = a("gl_st") + ffi.offsetof("struct gravity_load_state", "gmat_q16")
    for _ in range(3):  # G and g_plan as the feed-forward left them; u_meas = u_ref
        emu.call("grav_step", a("g_cfg"), a("g_st"), a("gl_u"), a("gl_u"), a("gl_g0"),
                 a("gl_g0"), gmat)
    text = toolchain.section_sizes(elf)[".text"]
    return (f"{toolchain.TARGETS[key].name:10s} N = {modules:2d}, module {index:2d}: "
            f"gravity_feedforward {feedforward:9,d} instructions ({ff_stack} B stack), "
            f"grav_step {emu.instructions:5,d} ({emu.stack_bytes} B); image .text {text} B")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--modules", type=int, help="one arm (default: the table's arms)")
    parser.add_argument("--index", type=int, default=1)
    parser.add_argument("--core", choices=list(toolchain.TARGETS),
                        help="one core (default: both)")
    args = parser.parse_args(argv)
    reason = toolchain.available()
    if reason:
        print(reason, file=sys.stderr)
        return 2
    if args.modules is not None and not 1 <= args.index <= args.modules <= 64:
        print(f"--modules/--index: need 1 <= index <= modules <= 64, got "
              f"{args.index}/{args.modules}", file=sys.stderr)
        return 2
    arms = DEFAULT_ARMS if args.modules is None else ((args.modules, args.index),)
    folder = Path(tempfile.mkdtemp(prefix="softarm-gravity-"))
    for key in (args.core,) if args.core else tuple(toolchain.TARGETS):
        for modules, index in arms:
            print(measure(modules, index, key, folder))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
