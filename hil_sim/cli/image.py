"""``softarm image --modules N --index I --out node_image.c``: one module's firmware image as C.

Writes the boot image of module I of an N-module arm: its const configuration and receive
tables and its power-on state (struct module_node), as designated initialisers generated
from the same Python objects the simulator boots (hil_sim/cortexm/image.py). A port compiles
it with firmware/c/*.c and supplies the two transmit functions the image names,

    int32_t port_arm_send(void *ctx, uint32_t can_id, const uint8_t *data, int32_t length);
    int32_t port_hil_send(void *ctx, uint32_t can_id, const uint8_t *data, int32_t length);

(ctx is NULL: a port that needs one sets node.arm_port.ctx at boot), then calls the handlers
and tasks of firmware/c/node.h with ``&node`` (docs/porting.md). ``--topologies 6,7`` adds
the const entries of the other arm sizes the module may be re-formed to (firmware built with
-DSOFTARM_TOPOLOGY=1; docs/porting.md, "Topologies"). Exit codes: 0 written,
2 bad options or no C build here.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from firmware import frames
from firmware.node import NodeConfig
from firmware.port import NullPort
from hil_sim import cfirmware
from hil_sim.cortexm import image
from hil_sim.outputs import check_file_out

PORT_PROTOTYPES = (
    "int32_t port_arm_send(void *ctx, uint32_t can_id, const uint8_t *data, int32_t length);\n"
    "int32_t port_hil_send(void *ctx, uint32_t can_id, const uint8_t *data, int32_t length);")
PORT_OVERRIDES = {"node.arm_port": "{port_arm_send, 0}", "node.hil_port": "{port_hil_send, 0}"}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``softarm image``."""
    parser.add_argument("--modules", type=int, required=True, help="modules N of the arm")
    parser.add_argument("--index", type=int, required=True, help="this module's index, 1..N")
    parser.add_argument("--fd", action="store_true", help="CAN FD arm bus (the FD tip frame)")
    parser.add_argument("--law", choices=("default", "paper"), default="default",
                        help="the kinematic law; default: default")
    parser.add_argument("--kinematic-hz", type=float, default=100.0,
                        help="kinematic task rate [Hz]; default 100")
    parser.add_argument("--dynamic-hz", type=float, default=1000.0,
                        help="dynamic task rate [Hz]; default 1000")
    parser.add_argument("--topologies", default="", metavar="N,N,...",
                        help="other arm sizes the module may be re-formed to at run time "
                             "(issue 19; compile the firmware with -DSOFTARM_TOPOLOGY=1)")
    parser.add_argument("--out", type=Path, required=True, help="the C file to write")


def source(args: argparse.Namespace) -> str:
    """The image's C source (ValueError naming a bad option)."""
    if not 1 <= args.modules <= frames.MAX_MODULES:
        raise ValueError(f"--modules: must be in 1..{frames.MAX_MODULES}, got {args.modules}")
    if not 1 <= args.index <= args.modules:
        raise ValueError(f"--index: must be in 1..{args.modules}, got {args.index}")
    cfg = NodeConfig(modules=args.modules, index=args.index, fd=args.fd,
                     kinematic_hz=args.kinematic_hz, agent={"law": args.law},
                     dynamic={"rate_hz": args.dynamic_hz})
    from hil_sim.cnode import CModuleNode
    node = CModuleNode(cfg, NullPort(), NullPort(), topologies=topologies(args.topologies))
    lib, ffi = cfirmware.load()
    return image.c_source(ffi, node.c_objects(), PORT_OVERRIDES, preamble=PORT_PROTOTYPES)


def topologies(text: str) -> list[int]:
    """``--topologies``' arm sizes (ValueError naming the option and the bad entry)."""
    sizes = []
    for entry in filter(None, (e.strip() for e in text.split(","))):
        if not entry.isdigit() or not 1 <= int(entry) <= frames.MAX_MODULES:
            raise ValueError(f"--topologies: each entry must be an arm size in "
                             f"1..{frames.MAX_MODULES}, got {entry!r}")
        sizes.append(int(entry))
    return sizes


def run(args: argparse.Namespace) -> int:
    """Write the image; 2 on bad options or without a C build."""
    try:
        check_file_out(args.out, "--out")
        text = source(args)
    except cfirmware.CBuildError as exc:
        print(f"softarm image: {exc}")
        return 2
    args.out.write_text(text)
    print(f"wrote {args.out} (module {args.index} of {args.modules})")
    return 0
