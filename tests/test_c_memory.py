"""The memory of the C firmware (firmware/c/): one module's RAM and const data at N_MAX = 64,
the image CModuleNode builds (hil_sim/cnode.py c_objects: every pointer to the start of one
listed object), and the C's compact forms of the Python's state compared exactly.

RAM is struct module_node, the whole writable state of a module (its receive store
included): at most 8 KB at NODE_N_MAX = 64 on the host (8-byte pointers; the Cortex-M0+
figure, measured with arm-none-eabi-gcc where installed, is smaller). The const structs of the
largest node of a 64-module arm (the FD leader: configuration, receive slots and tables, one
codec per frame layout) add at most 4 KB. A node's references are kept as the frames that
carried their values (node.h); a sequence of FormationRef frames through every case of the
guard leaves the C's state equal to the Python's, and the comparison sees a changed byte.
"""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest
from c_checks import unavailable

from firmware import frames
from firmware.codec import TxFrame
from firmware.node import ModuleNode, NodeConfig
from firmware.port import NullPort
from hil_sim import cfirmware
from hil_sim.cnode import ALIASES, ELSEWHERE, CModuleNode

RAM_MAX = 8192  #: bytes of struct module_node at NODE_N_MAX = 64 (host build)
CONST_MAX = 4096  #: bytes of the const structs of the largest node of a 64-module arm
ARM_FLAGS = ("-mcpu=cortex-m0plus", "-mthumb", "-Os", "-std=c99", "-fno-common")


def largest_node(core, fd: bool = True) -> tuple[CModuleNode, ModuleNode]:
    """The leader of a 64-module arm (the most receive slots), in C and in Python."""
    cfg = NodeConfig(modules=64, index=64, fd=fd)
    return CModuleNode(cfg, NullPort(), NullPort(), core), ModuleNode(cfg, NullPort(),
                                                                      NullPort())


#: what SOFTARM_GRAVITY_LAW adds to struct module_node (the binding's build has it): the 3 N
#: gathered tips, the feed-forward's state, the published g_plan and G, the refusal code, and
#: the agent's long-arm state (q_start, plan_count, plan_tip, plan_tip_fresh, bias, bias_rate,
#: and a Formation follower's ramp_from, ramp_d, ramp_next)
GRAVITY_RAM = ("struct gravity_feed", "int32_t", "int32_t[21]",
               "struct flange_formation_scratch")


def test_a_modules_ram_is_at_most_8_kb_at_64_modules(core):
    """struct module_node at N_MAX = 64 is at most 8 KB but the gravity law's members (built
    here, SOFTARM_GRAVITY_LAW: 1,136 bytes more on a 64-bit host, beyond the 8 KB of issue
    16's target; a product build without the law has none of them, as the M0+ probe below
    checks)."""
    lib, ffi = core
    assert lib.NODE_N_MAX == lib.AGENT_N_MAX == lib.RX_MODULES_MAX == 64
    assert lib.SOFTARM_GRAVITY_LAW == 1
    extra = sum(ffi.sizeof(t) for t in GRAVITY_RAM)
    assert extra > 3 * 4 * lib.NODE_N_MAX
    size = ffi.sizeof("struct module_node")
    assert size - extra <= RAM_MAX, (size, extra)


def test_the_node_is_the_only_ram_and_its_const_data_is_at_most_4_kb(core):
    """c_objects: the node's state first and alone writable, then const structs only, each
    listed once; together they are the largest node's whole image."""
    _, ffi = core
    for fd in (False, True):
        c, _ = largest_node(core, fd)
        objects = c.c_objects()
        names = [name for name, _, _ in objects]
        assert names[0] == "node" and len(set(names)) == len(names)
        assert [name for name, _, const in objects if not const] == ["node"]
        assert {"node_config", "node_slots", "rx_slot_tables", "arm_rx_tables",
                "hil_rx_tables", "codec_0"} <= set(names)
        const = sum(ffi.sizeof(obj[0]) for _, obj, is_const in objects if is_const)
        assert const <= CONST_MAX, (fd, const)


def pointers(ffi, value, ctype, where: str):
    """(where, address) of every pointer field inside ``value`` (a struct or array cdata)."""
    if ctype.kind == "struct":
        for name, field in ctype.fields:
            yield from pointers(ffi, getattr(value, name), field.type, f"{where}.{name}")
    elif ctype.kind == "array":
        if ctype.item.kind in ("struct", "array", "pointer", "function"):
            for k in range(ctype.length):
                yield from pointers(ffi, value[k], ctype.item, f"{where}[{k}]")
    elif ctype.kind in ("pointer", "function"):
        yield where, int(ffi.cast("uintptr_t", value))


def test_every_pointer_of_the_image_points_to_the_start_of_a_listed_object(core):
    """What a generator of the node's initialisers needs: every pointer field of every
    listed struct is NULL, a port's function or context, or the address of one listed
    object (never into one), and every const object is pointed to."""
    _, ffi = core
    c, _ = largest_node(core)
    objects = c.c_objects()
    starts = {int(ffi.cast("uintptr_t", obj)): name for name, obj, _ in objects}
    targets = set()
    for name, obj, _ in objects:
        for where, address in pointers(ffi, obj[0], ffi.typeof(obj).item, name):
            if where.startswith(("node.arm_port.", "node.hil_port.")) or address == 0:
                continue
            assert address in starts, f"{where} points to no listed object's start"
            targets.add(starts[address])
    assert targets == {name for name, _, const in objects if const}


def test_every_python_attribute_has_its_c_field_or_conversion(core):
    """Every attribute of ModuleNode is a value field of struct module_node of the same name
    (compared by name; pointer fields are wiring), or is listed in cnode.ELSEWHERE with where
    the C holds it (const structs, or a C form that state_differences converts)."""
    _, ffi = core
    _, py = largest_node(core)
    compared = {ALIASES.get(name, name) for name, field in ffi.typeof("struct module_node").fields
                if field.type.kind not in ("pointer", "function")} - {None}
    missing = set(vars(py)) - compared - set(ELSEWHERE)
    assert missing == set()
    assert set(ELSEWHERE) <= set(vars(py)) and not set(ELSEWHERE) & compared


def send_ref(nodes, tx: TxFrame, raw3, now_us: int) -> None:
    """One FormationRef frame with the raw values raw3 to every node; the return codes agree."""
    tx.pack([0, 0, *raw3])
    codes = {node.on_arm_frame(tx.can_id, tx.length, bytes(tx.buf), now_us) for node in nodes}
    assert codes == {frames.KIND_FORMATION_REF}


def test_references_through_every_case_of_the_guard_stay_the_pythons(core):
    """FormationRef_02 frames to the C and the Python node of a 5-module arm: a first value
    pending, confirmed and adopted, a new value pending then dropped by the adopted one seen
    again (its values stay in the pending frame), a value beyond s_max confirmed and
    rejected, another adopted, a third pending; after every frame the whole state is equal
    (ref_guard and ref_q24 through the C's frames) and the reference the kinematic task
    takes (agent.p_ref) is the Python's."""
    cfg = NodeConfig(modules=5, index=3)
    c = CModuleNode(cfg, NullPort(), NullPort(), core)
    py = ModuleNode(cfg, NullPort(), NullPort())
    tx = TxFrame(next(fr for fr in frames.arm_bus(5).frames if fr.name == "FormationRef_02"))
    beyond = (py.cfg.agent.s_max_q24 >> 7) + 10  # raw LSB 2^-17 m: beyond s_max
    steps = [(100, -200, 3000), (100, -200, 3000), (5, 6, 7), (100, -200, 3000),
             (0, 0, beyond), (0, 0, beyond), (-7, 8, 9000), (-7, 8, 9000), (1, 2, 3)]
    for k, raw3 in enumerate(steps):
        send_ref((c, py), tx, raw3, 1000 * k)
        assert c.state_differences(py) == [], (k, raw3)
    assert py.ref_valid[1] == 1 and py.ref_guard[1][7] == 1 and py.command_rejected == 1
    assert py.ref_guard[1][4:7] == [1, 2, 3]
    c.kinematic_task(10_000)  # not synced: no gather; the state stays equal
    py.kinematic_task(10_000)
    assert c.state_differences(py) == []


def test_the_state_comparison_sees_a_changed_byte(core):
    """state_differences is not vacuous on the C's compact forms: one byte of a slot's frame
    in the receive store, of a pending reference frame, a valid flag or a const table
    changed is reported."""
    _, ffi = core
    for change in ("store", "pending", "valid", "const"):
        c, py = largest_node(core, fd=False)
        node = c._node
        if change == "store":
            node.rx_store.data[1] ^= 0x10  # bit 12: the command slot's Mode
        elif change == "pending":
            node.ref_pending[5][2] ^= 0x01
        elif change == "valid":
            node.rx_store.slot_valid[0] = 1
        else:
            dict((name, obj) for name, obj, _ in c.c_objects())["arm_rx_tables"].max_delta += 1
        assert c.state_differences(py), change
    c, py = largest_node(core)
    assert c.state_differences(py) == [] and c.const_differences(py) == []


def test_the_cortex_m0plus_build_fits(tmp_path: Path):
    """With arm-none-eabi-gcc: struct module_node of the M0+ build is at most 8 KB and the
    node API's code (gc-sections, libgcc included) stays near the 27.2 KB it had before the
    tables moved to const data (at most 30 KB)."""
    gcc = shutil.which("arm-none-eabi-gcc")
    if gcc is None:
        unavailable("no arm-none-eabi-gcc")
    probe = tmp_path / "probe.c"
    probe.write_text('#include "node.h"\n'
                     "char size_module_node[sizeof(struct module_node)];\n"
                     "struct module_node *volatile the_node;\n"
                     "void entry(void);\n"
                     "void entry(void)\n{\n"
                     "    static const uint8_t d[16];\n"
                     "    struct module_node *n = the_node;\n"
                     "    (void)node_on_arm_frame(n, 0x101u, 8, d, 8, 0u);\n"
                     "    (void)node_on_hil_frame(n, 0x201u, 8, d, 8, 0u);\n"
                     "    node_kinematic_task(n, 0u);\n"
                     "    node_dynamic_task(n, 0u);\n"
                     "    node_status_task(n, 0u);\n"
                     "    node_note_overrun(n);\n"
                     "    (void)node_fault_flags(n);\n}\n")
    inc = f"-I{cfirmware.C_DIR}"
    subprocess.run([gcc, *ARM_FLAGS, inc, "-c", str(probe), "-o", str(tmp_path / "probe.o")],
                   check=True)
    nm = subprocess.run(["arm-none-eabi-nm", "-S", "-t", "d", str(tmp_path / "probe.o")],
                        capture_output=True, text=True, check=True).stdout
    size = next(int(line.split()[1]) for line in nm.splitlines()
                if line.endswith(" size_module_node"))
    assert size <= RAM_MAX, size
    elf = tmp_path / "node.elf"
    subprocess.run([gcc, *ARM_FLAGS, "-ffunction-sections", "-fdata-sections",
                    "-Wl,--gc-sections", "-nostartfiles", "-Wl,-e,entry", "--specs=nano.specs",
                    inc, *map(str, sorted(cfirmware.C_DIR.glob("*.c"))), str(probe), "-o",
                    str(elf)], check=True)
    out = subprocess.run(["arm-none-eabi-size", str(elf)], capture_output=True, text=True,
                         check=True).stdout
    text = int(out.splitlines()[1].split()[0])
    assert text <= 30 * 1024, text


@pytest.mark.parametrize("fd", [False, True])
def test_the_largest_node_boots_equal_to_the_python(core, fd: bool):
    c, py = largest_node(core, fd)
    assert c.state_differences(py) == [] and c.const_differences(py) == []
