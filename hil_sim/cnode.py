"""The C firmware (firmware/c/node.c) as a drop-in for :class:`firmware.node.ModuleNode`.

``CModuleNode(cfg, arm_port, hil_port)`` takes the Python node's arguments and offers what its
drivers use (the receive handlers, the tasks, ``note_overrun``, and the state the loops
record: ``state``, ``stale_neighbours``, ``fault_flags``, ``agent.q_cmd``, the receive
counters). At boot a Python node is built from the same configuration and its image is made
as a generator would write an MCU's: the const structs (configuration, receive slots and
tables, one codec per frame layout; hil_sim/cimage.py) each allocated once, the state (one
``struct module_node``, its receive store included) filled from the Python's initial state
and pointed at them; for a node that may be re-formed at run time (``topologies``: the other
arm sizes a run reaches) also a const entry per size, each from a Python node of that
size's configuration (``struct node_topologies``, firmware/c/node.h). ``c_objects()`` lists
every one. From then on the C runs alone. Every
frame the C sends lands in an outbox (hil_sim/c/sim_port.c) that is drained, in order, into
the Python port right after the call that sent it, so the buses see what the Python node
would send.

The clock: ``now_us`` is handed to the C modulo 2^32 (its free-running 32-bit counter).
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

from firmware.codec import FrameCodec
from firmware.node import ModuleNode, NodeConfig
from firmware.port import NullPort, TxPort
from hil_sim import cfirmware
from hil_sim.cimage import CheckerImage, Image, frame_bytes

U32 = 0xFFFFFFFF
#: C fields without a Python attribute of the same form (set and compared by hand below:
#: the receive store through hil_sim/cimage.py, the references' frames as ref_guard and
#: ref_q24, the measurement time as pose_measured_us, the dynamic state as the union's
#: member of the law; the agent's scratch, the family model's work space, and the arm
#: receive's raw_rx, guard_rx and raw_ref_rx are intermediates only, neither set nor compared;
#: grav_refused, the gravity feed-forward's last refusal code, has no Python counterpart: the
#: Python's unbounded ints never refuse, so it must stay 0)
ALIASES: dict[str, str | None] = {"is_signed": "signed", "arm_port": None, "hil_port": None,
                                  "rx_store": None, "ref_adopted": None, "ref_pending": None,
                                  "ref_pending_flag": None, "pose_measured_valid": None,
                                  "pose_measured_us": None, "scratch": None,
                                  "flange_formation": None,
                                  "raw_rx": None, "guard_rx": None, "raw_ref_rx": None,
                                  "dyn": None, "grav_refused": None}
#: more C fields without a Python value under eq. (14), where NodeConfig's grav and grav_load
#: and ModuleNode's grav are None (the C's stay zero)
EQ14_ALIASES: dict[str, str | None] = {"grav": None, "grav_load": None}
#: ModuleNode's attributes without a C field of the same name, and where the C holds them
ELSEWHERE: dict[str, str] = {
    "cfg": "const node_config (the current topology's)", "arm_port": "the port",
    "hil_port": "the port",
    "slot_command": "const node_slots", "slot_target": "const node_slots",
    "slot_tracker_pos": "const node_slots", "slot_tracker_rot": "const node_slots",
    "slot_tip": "const node_slots", "slot_ref": "const node_slots",
    "slot_pose_pos": "const node_slots", "slot_pose_rot": "const node_slots",
    "slot_gravity": "const node_slots", "ref_guard": "ref_adopted, ref_pending, ref_valid, "
    "ref_pending_flag", "ref_q24": "ref_adopted",
    "pose_measured_us": "pose_measured_valid, pose_measured_us (0 while the Python's is -1)",
    # the dynamic state: a union of eq. (14)'s and the gravity law's, the member by the law
    "dyn": "dyn.eq14 or dyn.grav (union node_dyn, the member cfg->gravity_law selects)"}
#: the transmitted frames (their lengths are their const codecs')
TX_FRAMES = ("tx_tip", "tx_status", "tx_pressure")


class _RxCounters:
    """A receive checker's counters, read from the C (what the loops report)."""

    def __init__(self, rx: Any, lib: Any) -> None:
        self._rx = rx
        self._lib = lib

    @property
    def counts(self) -> list[int]:
        return list(self._rx.counts)

    @property
    def accepted(self) -> int:
        return int(self._rx.accepted)

    @property
    def lost(self) -> int:
        return int(self._rx.lost)

    def rejected(self) -> int:
        return int(self._lib.rx_checker_rejected(self._rx))


class _AgentView:
    """The agent's commanded configuration, read from the C."""

    def __init__(self, agent: Any) -> None:
        self._agent = agent

    @property
    def q_cmd(self) -> list[int]:
        return list(self._agent.q_cmd)


class CModuleNode:
    """Module ``cfg.index``'s firmware in C (see the module docstring)."""

    def __init__(self, cfg: NodeConfig, arm_port: TxPort, hil_port: TxPort,
                 core: tuple[Any, Any] | None = None, topologies: Iterable[int] = ()
                 ) -> None:
        """``topologies``: the other arm sizes N the node may be re-formed to at run time
        (HostCommand's ModuleCount and TopologyVersion); its image holds an entry for each
        with N >= its index (the others are not arms it is part of), besides the boot N.
        The C node refuses any other announced N with FAULT_CONFIG (the Python node would
        re-form: give every N the run reaches)."""
        lib, ffi = core if core is not None else cfirmware.load()
        a = cfg.agent
        if (cfg.gravity_law or a.flange or a.plan_steps or a.bias_w_q24 or a.follower_ik) \
                and not lib.SOFTARM_GRAVITY_LAW:
            raise ValueError("dynamic_law 'gravity' / agent.family_frames 'flange' / "
                             "agent.plan_s_per_module / agent.tip_bias_tau_s / "
                             "agent.follower_ik: this C build has no SOFTARM_GRAVITY_LAW")
        self._aliases = ALIASES if cfg.gravity_law else ALIASES | EQ14_ALIASES
        self._lib = lib
        self._ffi = ffi
        self.cfg = cfg
        self.arm_port = arm_port
        self.hil_port = hil_port
        image = ModuleNode(cfg, NullPort(), NullPort())
        node = ffi.new("struct module_node *")
        self._node = node
        self._image = Image((lib, ffi), ffi.addressof(node, "rx_store"))
        aliases = self._aliases
        config = self._image.new("node_config", "struct node_config *")
        cfirmware.copy_to_c(ffi, config, image.cfg, aliases)
        slots = self._image.new("node_slots", "struct node_slots *")
        cfirmware.copy_to_c(ffi, slots, image, aliases)
        node.cfg = config
        node.slots = slots
        cfirmware.copy_to_c(ffi, node, image, aliases)
        cfirmware.copy_to_c(ffi, self._dyn(), image.dyn, aliases)
        # the sensor slots first in the store: a topology change re-lays out the arm
        # bus's slots behind them (rx_checker_retable)
        self._hil_image = self._image.checker("hil_rx", image.hil_rx,
                                              ffi.addressof(node, "hil_rx"))
        arm = self._image.checker("arm_rx", image.arm_rx, ffi.addressof(node, "arm_rx"))
        #: the arm checker's image per topology N (its tables and slot layout)
        self._arm_images = {cfg.modules: arm}
        self._topologies(image, topologies)
        for name in TX_FRAMES:
            getattr(node, name).codec = self._image.codec(getattr(image, name).codec)
        self._load_references(image)
        node.pose_measured_valid = 1 if image.pose_measured_us >= 0 else 0
        node.pose_measured_us = max(image.pose_measured_us, 0) & U32
        self._arm_box = ffi.new("struct sim_outbox *")
        self._hil_box = ffi.new("struct sim_outbox *")
        send = ffi.addressof(lib, "sim_outbox_send")
        node.arm_port.can_send = send
        node.arm_port.ctx = self._arm_box
        node.hil_port.can_send = send
        node.hil_port.ctx = self._hil_box
        self.agent = _AgentView(node.agent)
        self.arm_rx = _RxCounters(ffi.addressof(node.arm_rx), lib)
        self.hil_rx = _RxCounters(ffi.addressof(node.hil_rx), lib)
        self._const = self._const_bytes()

    def _topologies(self, boot: ModuleNode, sizes: Iterable[int]) -> None:
        """The const struct node_topologies, if ``sizes`` holds another size the module is
        part of: the boot topology's entry and one per such size (each from a Python node of
        ``cfg.for_modules(N)``: its configuration, receive slots, and arm-bus tables whose
        slot tables lay out the same sensor slots first)."""
        lib, ffi, image = self._lib, self._ffi, self._image
        cfg = self.cfg
        others = sorted({n for n in sizes if n != cfg.modules and n >= cfg.index})
        if not others:
            return  # no table: the node stays at its N (config.topologies NULL)
        if not lib.SOFTARM_TOPOLOGY:
            raise ValueError(f"topologies: {others}: this C build has no SOFTARM_TOPOLOGY")
        if len(others) + 1 > lib.NODE_TOPOLOGIES_MAX:
            raise ValueError(f"topologies: {len(others) + 1} arm sizes, beyond the C's "
                             f"NODE_TOPOLOGIES_MAX ({lib.NODE_TOPOLOGIES_MAX})")
        table = image.new("topologies", "struct node_topologies *")
        node = self._node
        entries = [(cfg.modules, node.cfg, node.slots, self._arm_images[cfg.modules].tables)]
        orders = {cfg.modules: list(boot.arm_rx.slot_id)}
        for n in others:
            py = ModuleNode(cfg.for_modules(n), NullPort(), NullPort())
            config = image.new(f"topology_{n}_node_config", "struct node_config *")
            cfirmware.copy_to_c(ffi, config, py.cfg, self._aliases)
            slots = image.new(f"topology_{n}_node_slots", "struct node_slots *")
            cfirmware.copy_to_c(ffi, slots, py, self._aliases)
            layout = image.new_layout(f"topology_{n}_rx_slot_tables")
            image.lay_out("hil_rx", py.hil_rx, layout)
            tables = image.tables(f"topology_{n}_arm_rx", py.arm_rx, layout)
            self._arm_images[n] = CheckerImage(image, tables, ffi.addressof(node, "arm_rx"),
                                               py.arm_rx.codecs)
            orders[n] = list(py.arm_rx.slot_id)
            entries.append((n, config, slots, tables))
        for a, ids_a in orders.items():  # rx_checker_retable's precondition
            for b, ids_b in orders.items():
                both = set(ids_a) & set(ids_b)
                if [i for i in ids_a if i in both] != [i for i in ids_b if i in both]:
                    raise ValueError(f"topologies: the arm slots of N = {a} and N = {b} "
                                     "come in different orders")
        table.count = len(entries)
        for k, (_, config, slots, tables) in enumerate(entries):
            table.entry[k].cfg = config
            table.entry[k].slots = slots
            table.entry[k].arm_tables = tables
            config.topologies = table

    def _arm_image(self) -> CheckerImage:
        """The arm checker's image of the node's current topology."""
        return self._arm_images[int(self._node.cfg.modules)]

    def _dyn(self) -> Any:
        """The member of the C's union node_dyn that the node's law uses (cdata)."""
        return self._node.dyn.grav if self.cfg.gravity_law else self._node.dyn.eq14

    def c_objects(self) -> list[tuple[str, Any, bool]]:
        """Every separately allocated top-level C object of this node as (C identifier, cdata
        pointer to the struct, is_const): the node's state first (``node``: all of its RAM,
        the receive store included), then the const structs it reaches (``node_config``,
        ``node_slots``, ``rx_slot_tables``, ``arm_rx_tables``, ``hil_rx_tables``, and
        ``codec_0`` .. one per frame layout). Every pointer field of these structs points to
        the start of one of them, or is a port's function or context (the simulator's
        outboxes, not firmware), or NULL."""
        return [("node", self._node, False), *self._image.objects]

    def _ref_codec(self, image: ModuleNode, j: int) -> FrameCodec:
        """The codec of module j + 1's FormationRef frame."""
        return image.arm_rx.codecs[image.slot_ref[j]]

    def _load_references(self, image: ModuleNode) -> None:
        """The Python's guard states of the references into the C's frames and flags (the
        adopted values in the frame ref_adopted, of which ref_q24 is the fixed point)."""
        node = self._node
        for j, guard in enumerate(image.ref_guard):
            if image.slot_ref[j] < 0:
                continue
            fc = self._ref_codec(image, j)
            adopted = frame_bytes(fc, [0, 0, *guard[0:3]], self._lib.NODE_REF_BYTES)
            pending = frame_bytes(fc, [0, 0, *guard[4:7]], self._lib.NODE_REF_BYTES)
            node.ref_adopted[j][0:len(adopted)] = list(adopted)
            node.ref_pending[j][0:len(pending)] = list(pending)
            node.ref_pending_flag[j] = guard[7]
            if self._references(image)[j][1] != image.ref_q24[3 * j:3 * j + 3]:
                raise ValueError(f"ref_q24 of module {j + 1} is not its adopted values: the C "
                                 "image cannot hold that state")

    def _references(self, image: ModuleNode) -> list[tuple[list[int], list[int]]]:
        """Each module's reference in the C as the Python holds it: (ref_guard[j],
        ref_q24[3 j .. 3 j + 2])."""
        node, ffi = self._node, self._ffi
        out = []
        for j in range(len(image.ref_guard)):
            if image.slot_ref[j] < 0:
                out.append((list(image.ref_guard[j]), image.ref_q24[3 * j:3 * j + 3]))
                continue
            fc = self._ref_codec(image, j)
            adopted = [0] * fc.n_signals
            pending = [0] * fc.n_signals
            fc.unpack(bytes(ffi.buffer(node.ref_adopted[j])), adopted)
            fc.unpack(bytes(ffi.buffer(node.ref_pending[j])), pending)
            fx = [0] * fc.n_signals
            fc.to_fixed(adopted, fx)
            out.append(([*adopted[2:5], int(node.ref_valid[j]), *pending[2:5],
                         int(node.ref_pending_flag[j])], fx[2:5]))
        return out

    def _const_bytes(self) -> bytes:
        return b"".join(bytes(self._ffi.buffer(obj)) for _, obj, const in self.c_objects()
                        if const)

    def _drain(self, box: Any, port: TxPort) -> None:
        count = box.count
        if count:
            box.count = 0
            buffer = self._ffi.buffer
            for k in range(count):
                length = box.length[k]
                port.send(box.can_id[k], bytearray(buffer(box.data[k], length)), length)

    # --- what the drivers call ----------------------------------------------------------
    def on_arm_frame(self, can_id: int, dlc: int, data: bytes | bytearray, now_us: int) -> int:
        """One arm-bus frame into the C receive path; its rx_check code."""
        return self._lib.node_on_arm_frame(self._node, can_id & U32, dlc,
                                           self._ffi.from_buffer("uint8_t[]", data), len(data),
                                           now_us & U32)

    def on_hil_frame(self, can_id: int, dlc: int, data: bytes | bytearray, now_us: int) -> int:
        """One sensor frame into the C receive path; its rx_check code."""
        return self._lib.node_on_hil_frame(self._node, can_id & U32, dlc,
                                           self._ffi.from_buffer("uint8_t[]", data), len(data),
                                           now_us & U32)

    def kinematic_task(self, now_us: int) -> None:
        """The C kinematic task; its tip frame goes out on the arm port."""
        self._lib.node_kinematic_task(self._node, now_us & U32)
        self._drain(self._arm_box, self.arm_port)

    def dynamic_task(self, now_us: int) -> None:
        """The C dynamic task; its pressure frame goes out on the HIL port."""
        self._lib.node_dynamic_task(self._node, now_us & U32)
        self._drain(self._hil_box, self.hil_port)

    @property
    def hil_outbox(self) -> Any:
        """The ``struct sim_outbox *`` that collects this node's HIL frames (the closed
        loop's direct HIL channel hands them on in C: hil_sim/hil_link.py)."""
        return self._hil_box

    @property
    def c_node(self) -> Any:
        """The ``struct module_node *`` of this node (its whole RAM)."""
        return self._node

    def status_task(self, now_us: int) -> None:
        """The C heartbeat; its status frame goes out on the arm port."""
        self._lib.node_status_task(self._node, now_us & U32)
        self._drain(self._arm_box, self.arm_port)

    def note_overrun(self) -> None:
        """A task started after its deadline."""
        self._lib.node_note_overrun(self._node)

    # --- what the loops record ----------------------------------------------------------
    @property
    def state(self) -> int:
        return int(self._node.state)

    @property
    def stale_neighbours(self) -> int:
        return int(self._node.stale_neighbours)

    @property
    def fault_flags(self) -> int:
        return int(self._lib.node_fault_flags(self._node))

    @property
    def sensor_rejected(self) -> int:
        return int(self._node.sensor_rejected)

    @property
    def overruns(self) -> int:
        return int(self._node.overruns)

    def state_differences(self, reference: ModuleNode) -> list[str]:
        """Where this node's whole C state differs from the Python node ``reference`` (every
        field of struct module_node against the attribute of the same name, and through
        explicit conversions those the C holds in other forms: the receive checkers' slots,
        the references' guards and fixed-point values, the measurement time; and the const
        structs unchanged since boot; empty: equal)."""
        node = self._node
        diffs = cfirmware.differences(self._ffi, node, reference, self._aliases)
        diffs += cfirmware.differences(self._ffi, self._dyn(), reference.dyn, self._aliases,
                                       "dyn.")
        if node.grav_refused != 0:
            diffs.append(f"grav_refused: C {node.grav_refused} (the Python never refuses)")
        diffs += self._arm_image().differences(reference.arm_rx, "arm_rx.")
        diffs += self._hil_image.differences(reference.hil_rx, "hil_rx.")
        for j, (guard, ref) in enumerate(self._references(reference)):
            if guard != reference.ref_guard[j]:
                diffs.append(f"ref_guard[{j}]: C {guard} != {reference.ref_guard[j]}")
            if ref != reference.ref_q24[3 * j:3 * j + 3]:
                diffs.append(f"ref_q24[{3 * j}:{3 * j + 3}]: C {ref} != "
                             f"{reference.ref_q24[3 * j:3 * j + 3]}")
        for name in TX_FRAMES:
            length = getattr(node, name).codec.length
            if length != getattr(reference, name).length:
                diffs.append(f"{name}.length: C {length} != {getattr(reference, name).length}")
        measured = reference.pose_measured_us
        if (node.pose_measured_valid, node.pose_measured_us) != \
                (int(measured >= 0), max(measured, 0) & U32):
            diffs.append(f"pose_measured_us: C {node.pose_measured_us} (valid "
                         f"{node.pose_measured_valid}) != {measured}")
        if self._const_bytes() != self._const:
            diffs.append("a const struct changed since boot")
        return diffs

    def const_differences(self, reference: ModuleNode) -> list[str]:
        """Where the C's const structs differ from the Python node's configuration and
        tables: node_config against cfg, node_slots against the slot_* attributes, each
        receive checker's tables (every ID's action, every slot's constants and codec)."""
        ffi, node = self._ffi, self._node
        return (cfirmware.differences(ffi, node.cfg, reference.cfg, self._aliases, "cfg.")
                + cfirmware.differences(ffi, node.slots, reference, self._aliases)
                + self._arm_image().table_differences(reference.arm_rx, "arm_rx.")
                + self._hil_image.table_differences(reference.hil_rx, "hil_rx."))
