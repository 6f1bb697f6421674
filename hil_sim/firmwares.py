"""Which firmware runs in the module nodes: the Python reference (firmware/) or its C twin
(firmware/c/, built with cffi and driven through hil_sim/cnode.py). Both take the same
NodeConfig and ports and put the same frames on the buses."""

from __future__ import annotations

import os
import sys
from collections.abc import Iterable

from firmware.node import ModuleNode, NodeConfig
from firmware.port import TxPort

FIRMWARES: tuple[str, ...] = ("python", "c")


def check_firmware(name: str) -> None:
    """ValueError unless ``name`` is a firmware that can run here (the C one needs a compiler
    and cffi: the reason in one line)."""
    if name not in FIRMWARES:
        raise ValueError(f"firmware: must be one of {FIRMWARES}, got {name!r}")
    if name == "c":
        from hil_sim import cfirmware

        try:
            cfirmware.load()
        except cfirmware.CBuildError as exc:
            raise ValueError(f"firmware: 'c' cannot run here: {exc} (the Python firmware "
                             "needs no compiler)") from None


def fast_firmware() -> str:
    """"c" where the C core builds here, else "python" with a one-line notice on stderr
    (under CI=true the build error is raised: CI must run the C core)."""
    from hil_sim import cfirmware

    try:
        cfirmware.load()
    except cfirmware.CBuildError as exc:
        if os.environ.get("CI") == "true":
            raise
        print(f"firmware: C core unavailable ({exc}); running the Python firmware",
              file=sys.stderr)
        return "python"
    return "c"


def make_node(name: str, cfg: NodeConfig, arm_port: TxPort, hil_port: TxPort,
              topologies: Iterable[int] = ()) -> ModuleNode:
    """A booted node of firmware ``name`` (checked by :func:`check_firmware`); the C node's
    image holds the arm sizes ``topologies`` too (the Python node re-forms to any N)."""
    check_firmware(name)
    if name == "c":
        from hil_sim.cnode import CModuleNode

        return CModuleNode(cfg, arm_port, hil_port,  # type: ignore[return-value]
                           topologies=topologies)
    return ModuleNode(cfg, arm_port, hil_port)
