"""The ONE definition of every CAN frame and signal of SoftArm-CAN, as plain data.

Everything else is generated from or configured by this module: the DBC files (host/bus/dbcgen.py),
docs/protocol.md, the firmware codecs (firmware/codec.py) and the receive checks
(firmware/rx_check.py). Standard library only; floats appear only in this definition (used at
init / generation time, never in a firmware step).

Buses
-----
- ``arm_bus(n)``: the arm bus, classic CAN 2.0A (11-bit IDs), 8-byte frames, 1 Mbit/s default.
- ``arm_bus(n, fd=True)``: the same frames over CAN FD; the module tip frame carries its three
  positions as IEEE-754 float32 signals (16-byte frame), every other frame keeps its layout.
- ``hil_bus(n)``: the plant I/O channel of the simulator (a separate bus): per-module sensor
  readings to the firmware and chamber pressure commands to the plant. On a real arm these are
  the module's own ADC/DAC and never load the arm bus.

Frame layout (every frame, AUTOSAR E2E profile 1 style, see firmware/e2e.py)
--------------------------------------------------------------------------
- byte 0: ``Crc`` CRC-8 SAE J1850 (poly 0x1D) over the data ID (= the frame's CAN ID, low byte
  then high byte) and bytes 1..length-1.
- bits 8..11: ``Counter`` alive counter 0..14 (profile 1: 15 is invalid), +1 per transmission.
- bits 12..: the payload signals, Intel byte order (little endian), ``start`` = LSB position.

Scaling
-------
Every integer signal's physical value is ``raw * 2**-frac_bits`` (offset 0): the factor is a power
of two, so the firmware converts its fixed-point values with shifts only: a value held with
``fw_frac_bits`` fractional bits (Q24 = 24 for metres and m/s^2, Q30 = 30 for quaternions, 16 for
kPa Q16, 0 for plain integers) maps to ``raw = round_half_up(fx >> (fw_frac_bits - frac_bits))``,
saturated to ``[raw_min, raw_max]``, never wrapped (except the rolling status counters, flagged
``wraps``). Float32 signals (FD profile) have factor 1 and ``is_float``.

Local tip position, classic profile: 17-bit signed, factor 2**-17 m (7.63 um LSB, range
-0.5 .. +0.49999 m): 3 x 17 = 51 of the 52 payload bits. A module's local tip is at most
~0.3 m from its base (L = 0.205 m, +12.7 % axial strain), so the range has margin, and the LSB
is 130x below the 1 mm tip tolerance. The firmware converts Q24 -> raw with ``>> 7``.

ID allocation (lower ID = higher priority; per-module frames ID = base + module index i, so a
module nearer the base wins arbitration among frames of the same kind):

===========  =====================  ========  =====================================
ID           frame                  sender    cycle
===========  =====================  ========  =====================================
0x010        HostCommand            HOST      100 ms (mode, strategy, graph, N, version)
0x011        HostTarget             HOST      100 ms (target p_d in {S_0})
0x020        TrackerPosition        TRACKER   10 ms  (world tip position)
0x021        TrackerOrientation     TRACKER   10 ms  (world tip quaternion)
0x030        AddrGrant              a module  20 ms while active (chain addressing)
0x031        AddrClaim              a module  20 ms while active (chain addressing)
0x100 + i    ModuleTip_i            MODULE_i  10 ms  (local tip p_i in {S_i-1})
0x200 + i    FormationRef_i         HOST      100 ms (reference local tip p_i,ref)
0x700 + i    ModuleStatus_i         MODULE_i  100 ms (heartbeat)
===========  =====================  ========  =====================================

The two addressing frames (firmware/addressing.py, docs/addressing.md) are sent by whichever
module is at that point of the power-on or join sequence, so they have one ID each and every
module among their transmitters (``Frame.senders``); they are sent only while addressing is
active (GenMsgSendType IfActive), at most once per cycle but for the answer to a claim.

HIL bus: 0x100 + i HilPressureCmd_i (MODULE_i -> PLANT, 1 ms), 0x200 + i HilTipPosition_i,
0x300 + i HilTipOrientation_i (PLANT -> MODULE_i, 1 ms), 0x400 + i HilGravity_i (10 ms).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from firmware import params
from firmware.commands import (
    GRAPH_ALL_TO_ALL,
    GRAPH_LEADER_STAR,
    GRAPH_PATH,
    MODE_HOLD,
    MODE_START,
    MODE_STOP,
    STRATEGY_BIPARTITE,
    STRATEGY_CONSENSUS,
    STRATEGY_FORMATION,
)

# --- limits and timing ------------------------------------------------------------------
MAX_MODULES: int = 64  #: module indexes 1..64 (the IDs leave room up to 0xFF)
DEFAULT_MODULES: int = 32  #: module count of the checked-in DBC files
KINEMATIC_PERIOD_MS: int = 10  #: consensus loop, one tip frame per module per period
DYNAMIC_PERIOD_MS: int = 1  #: PID loop: HIL sensor and pressure frames
STATUS_PERIOD_MS: int = 100  #: heartbeat
HOST_PERIOD_MS: int = 100  #: host command, target and formation references (repeated)
CLASSIC_LENGTH: int = 8  #: bytes of every classic frame
FD_TIP_LENGTH: int = 16  #: bytes of the FD tip frame (3 float32 after the E2E header)

# --- E2E header -------------------------------------------------------------------------
CRC_SIGNAL: str = "Crc"
COUNTER_SIGNAL: str = "Counter"
COUNTER_MAX: int = 14  #: AUTOSAR E2E profile 1: the alive counter runs 0..14
E2E_HEADER_SIGNALS: int = 2  #: Crc and Counter are the first two signals of every frame

# --- message kinds (firmware codes, unique over both buses) -----------------------------
KIND_HOST_COMMAND: int = 1
KIND_HOST_TARGET: int = 2
KIND_TRACKER_POSITION: int = 3
KIND_TRACKER_ORIENTATION: int = 4
KIND_MODULE_TIP: int = 5
KIND_FORMATION_REF: int = 6
KIND_MODULE_STATUS: int = 7
KIND_HIL_PRESSURE_CMD: int = 8
KIND_HIL_TIP_POSITION: int = 9
KIND_HIL_TIP_ORIENTATION: int = 10
KIND_HIL_GRAVITY: int = 11
KIND_ADDR_GRANT: int = 12
KIND_ADDR_CLAIM: int = 13
KIND_COUNT: int = 14  #: kind codes are 1..KIND_COUNT-1

# --- IDs ------------------------------------------------------------------------------------
ID_HOST_COMMAND: int = 0x010
ID_HOST_TARGET: int = 0x011
ID_TRACKER_POSITION: int = 0x020
ID_TRACKER_ORIENTATION: int = 0x021
ID_ADDR_GRANT: int = 0x030
ID_ADDR_CLAIM: int = 0x031
ID_BASE_MODULE_TIP: int = 0x100
ID_BASE_FORMATION_REF: int = 0x200
ID_BASE_MODULE_STATUS: int = 0x700
ID_BASE_HIL_PRESSURE_CMD: int = 0x100
ID_BASE_HIL_TIP_POSITION: int = 0x200
ID_BASE_HIL_TIP_ORIENTATION: int = 0x300
ID_BASE_HIL_GRAVITY: int = 0x400

# --- addressing frames (firmware/addressing.py packs them with these bit positions) ---------
ADDRESSING_PERIOD_MS: int = 20  #: claims and open invitations repeat at most this often
#: Serial: 30-bit serial number, bits 12..41 (every raw value and its range +-1 stays within
#: the C codec's int32, firmware/c/codec.h)
ADDR_SERIAL_BIT: int = 12
SERIAL_BITS: int = 30
ADDR_ADDRESS_BIT: int = 42  #: Address: 7-bit chain address 1..MAX_MODULES, bits 42..48
ADDR_VERDICT_BIT: int = 49  #: Verdict (AddrGrant): 2 bits, 49..50
ADDR_REASON_BIT: int = 51  #: Reason (AddrGrant): 3 bits, 51..53
SERIAL_MAX: int = (1 << SERIAL_BITS) - 1  #: serial numbers are 1..SERIAL_MAX (0: none)
#: AddrGrant.Verdict
ADDR_OPEN: int = 0  #: the sender's chain line is enabled: the next module may claim Address
ADDR_GRANTED: int = 1  #: Address is confirmed to the module with Serial
ADDR_REJECTED: int = 2  #: the claim of Serial for Address is rejected (Reason says why)
#: AddrGrant.Reason of a rejection (0 with OPEN and GRANTED)
ADDR_REASON_NONE: int = 0
ADDR_REASON_TAKEN: int = 1  #: Address is held by another serial
ADDR_REASON_NOT_ENABLED: int = 2  #: the chain line to Address is not enabled
ADDR_REASON_COLLISION: int = 3  #: a lower serial claimed Address in the same window

# --- enumerations -------------------------------------------------------------------------
STATE_INIT: int = 0
STATE_STOPPED: int = 1
STATE_RUNNING: int = 2
STATE_HOLD: int = 3
STATE_FAULT: int = 4

#: ModuleStatus.FaultFlags bits (bit number, name, meaning)
FAULT_BITS: tuple[tuple[int, str, str], ...] = (
    (0, "NEIGHBOUR_STALE", "a neighbour's tip frame is older than its timeout"),
    (1, "TRACKER_STALE", "leader only: tracker pose older than its timeout"),
    (2, "COMMAND_STALE", "host command or target older than its timeout"),
    (3, "LOOP_OVERRUN", "a control step missed its deadline since the last heartbeat"),
    (4, "PRESSURE_SATURATED", "a chamber pressure command hit its limit"),
    (5, "TIP_SATURATED", "the local tip position saturated the tip frame's range"),
    (6, "SENSOR", "a HIL/sensor frame was rejected or is stale"),
    (7, "CONFIG", "configuration inconsistent (e.g. HostCommand.ModuleCount != N)"),
)


@dataclass(frozen=True)
class Signal:
    """One signal: bit layout, scaling (factor 2**-frac_bits, offset 0) and firmware format.

    ``minimum``/``maximum`` are physical values [unit]; for integer signals they are exact
    multiples of the factor (``raw_min``/``raw_max``). ``fw_frac_bits`` is the number of
    fractional bits of the firmware's own representation (24 = Q24, 30 = Q30, 16 = kPa Q16,
    0 = plain integer). ``wraps``: rolling counter, packed modulo 2**size instead of saturated.
    """

    name: str
    start: int
    size: int
    signed: bool
    frac_bits: int
    fw_frac_bits: int
    minimum: float
    maximum: float
    unit: str
    comment: str
    is_float: bool = False
    wraps: bool = False
    choices: tuple[tuple[int, str], ...] = ()
    offset: float = 0.0

    @property
    def factor(self) -> float:
        """DBC factor (physical per raw unit)."""
        return 2.0 ** -self.frac_bits

    @property
    def shift(self) -> int:
        """Right shift from the firmware fixed-point value to the raw signal value."""
        return self.fw_frac_bits - self.frac_bits

    @property
    def raw_min(self) -> int:
        """Smallest valid raw value (integer signals)."""
        return round(self.minimum * 2**self.frac_bits)

    @property
    def raw_max(self) -> int:
        """Largest valid raw value (integer signals)."""
        return round(self.maximum * 2**self.frac_bits)


@dataclass(frozen=True)
class Frame:
    """One CAN frame: ID, length [bytes], cycle time [ms], sender, receivers and signals.

    ``module`` is the module index 1..N for per-module frames, 0 for global ones. ``signals``
    starts with the E2E header (Crc, Counter), then the payload. ``senders``: every
    transmitter of a frame that several nodes send (the DBC's BO_TX_BU_; ``sender`` is the
    first), empty for the usual one-sender frame. ``send_type``: the DBC's GenMsgSendType,
    "Cyclic" (every cycle) or "IfActive" (every cycle while its function is active).
    """

    name: str
    kind: int
    module: int
    can_id: int
    length: int
    cycle_ms: int
    sender: str
    receivers: tuple[str, ...]
    signals: tuple[Signal, ...]
    comment: str
    is_fd: bool = False
    senders: tuple[str, ...] = ()
    send_type: str = "Cyclic"


@dataclass(frozen=True)
class Bus:
    """A bus: its frames (ascending ID), its nodes, and its profile."""

    name: str
    n_modules: int
    fd: bool
    nodes: tuple[str, ...]
    frames: tuple[Frame, ...]
    comment: str


# --- building blocks -----------------------------------------------------------------------
HOST: str = "HOST"
TRACKER: str = "TRACKER"
PLANT: str = "PLANT"
HIL_BUS_NAME: str = "hil_io"


def module_node(i: int) -> str:
    """DBC node name of module i (1-based), e.g. MODULE_03."""
    return f"MODULE_{i:02d}"


def _e2e_header() -> tuple[Signal, Signal]:
    crc = Signal(CRC_SIGNAL, 0, 8, False, 0, 0, 0.0, 255.0, "",
                 "CRC-8 SAE J1850 (poly 0x1D), E2E profile 1, data ID = CAN ID (both bytes)")
    counter = Signal(COUNTER_SIGNAL, 8, 4, False, 0, 0, 0.0, float(COUNTER_MAX), "",
                     "E2E alive counter 0..14, +1 per transmission (15 is invalid)")
    return crc, counter


def _fixed_signal(name: str, start: int, size: int, frac_bits: int, fw_frac_bits: int,
                  unit: str, comment: str, minimum: float | None = None,
                  maximum: float | None = None) -> Signal:
    """A signed fixed-point signal; default range = everything the raw size can hold."""
    lo = -(1 << (size - 1)) * 2.0 ** -frac_bits if minimum is None else minimum
    hi = ((1 << (size - 1)) - 1) * 2.0 ** -frac_bits if maximum is None else maximum
    return Signal(name, start, size, True, frac_bits, fw_frac_bits, lo, hi, unit, comment)


def _vector3(prefix: str, frac_bits: int, fw_frac_bits: int, unit: str,
             what: str) -> tuple[Signal, Signal, Signal]:
    """Three 17-bit signed components at bits 12, 29, 46 (x, y, z)."""
    return tuple(
        _fixed_signal(f"{prefix}{axis}", 12 + 17 * k, 17, frac_bits, fw_frac_bits, unit,
                      f"{what}, {axis.lower()} component")
        for k, axis in enumerate("XYZ")
    )


def _enum_signal(name: str, start: int, size: int, choices: tuple[tuple[int, str], ...],
                 comment: str) -> Signal:
    return Signal(name, start, size, False, 0, 0, 0.0, float(choices[-1][0]), "", comment,
                  choices=choices)


def _uint_signal(name: str, start: int, size: int, comment: str, minimum: int = 0,
                 maximum: int | None = None, wraps: bool = False) -> Signal:
    hi = (1 << size) - 1 if maximum is None else maximum
    return Signal(name, start, size, False, 0, 0, float(minimum), float(hi), "", comment,
                  wraps=wraps)


# Position scalings (factor exponent) and the firmware formats they come from.
TIP_FRAC_BITS: int = 17  #: local positions: 2**-17 m LSB, +-0.5 m
WORLD_FRAC_BITS: int = 13  #: positions in {S_0}: 2**-13 m = 122 um LSB, +-8 m (64 x 0.23 m)
QUAT_FRAC_BITS: int = 16  #: quaternion x, y, z: 17-bit, 2**-16 LSB, -1 .. 1 - 2**-16
GRAVITY_FRAC_BITS: int = 12  #: m/s^2: 2**-12 LSB, +-16 m/s^2 (1.6 g)
PRESSURE_FRAC_BITS: int = 4  #: kPa: 2**-4 kPa = 62.5 Pa LSB
Q24: int = 24
Q30: int = 30
KPA_Q16: int = 16
PRESSURE_MAX_KPA: float = params.P_MAX_PA / 1000.0
PRESSURE_MIN_KPA: float = params.P_MIN_PA / 1000.0


def _modules(n: int) -> tuple[str, ...]:
    return tuple(module_node(i) for i in range(1, n + 1))


def _check_n(n_modules: int) -> None:
    if not isinstance(n_modules, int) or not 1 <= n_modules <= MAX_MODULES:
        raise ValueError(f"n_modules must be an int in 1..{MAX_MODULES}, got {n_modules!r}")


def _tip_signals(fd: bool) -> tuple[Signal, ...]:
    what = "local tip position p_i of module i in its base frame {S_i-1}"
    if not fd:
        return _vector3("Tip", TIP_FRAC_BITS, Q24, "m", what)
    return tuple(
        Signal(f"Tip{axis}", 16 + 32 * k, 32, True, 0, Q24, -0.5, 0.5, "m",
               f"{what}, {axis.lower()} component, IEEE-754 float32", is_float=True)
        for k, axis in enumerate("XYZ")
    )


def arm_bus(n_modules: int = DEFAULT_MODULES, fd: bool = False) -> Bus:
    """The arm bus for ``n_modules`` modules (1..MAX_MODULES), classic or CAN FD profile."""
    _check_n(n_modules)
    mods = _modules(n_modules)
    leader = module_node(n_modules)
    hdr = _e2e_header()
    frames: list[Frame] = [
        Frame("HostCommand", KIND_HOST_COMMAND, 0, ID_HOST_COMMAND, CLASSIC_LENGTH,
              HOST_PERIOD_MS, HOST, mods, hdr + (
                  _enum_signal("Mode", 12, 2, ((MODE_STOP, "STOP"), (MODE_START, "START"),
                                               (MODE_HOLD, "HOLD")),
                               "STOP: hold pressures at bias; START: run the laws; "
                               "HOLD: freeze the configuration reference"),
                  _enum_signal("Strategy", 14, 2, ((STRATEGY_CONSENSUS, "CONSENSUS"),
                                                   (STRATEGY_BIPARTITE, "BIPARTITE"),
                                                   (STRATEGY_FORMATION, "FORMATION")),
                               "kinematic law: (4) consensus, (9) bipartite, (10) formation"),
                  _enum_signal("Graph", 16, 2, ((GRAPH_PATH, "PATH"),
                                                (GRAPH_ALL_TO_ALL, "ALL_TO_ALL"),
                                                (GRAPH_LEADER_STAR, "LEADER_STAR")),
                               "communication graph the modules use (every tip frame is "
                               "broadcast anyway)"),
                  _uint_signal("ModuleCount", 18, 7, "number of modules N the host expects",
                               minimum=1, maximum=MAX_MODULES),
                  _uint_signal("TopologyVersion", 25, 8,
                               "topology version, rolling mod 256: the host steps it with "
                               "each change of N; a module adopts (N, version) once two "
                               "consecutive commands carry the same new pair",
                               wraps=True),
                  _uint_signal("CommandCheck", 48, 16,
                               "CRC-16/CCITT-FALSE of the data ID and Mode, Strategy, Graph, "
                               "ModuleCount (one byte each): the command is acted on at once "
                               "only if it matches"),
              ), "Mode, strategy and graph for all modules; repeated every 100 ms."),
        Frame("HostTarget", KIND_HOST_TARGET, 0, ID_HOST_TARGET, CLASSIC_LENGTH,
              HOST_PERIOD_MS, HOST, (leader,),
              hdr + _vector3("Target", WORLD_FRAC_BITS, Q24, "m",
                             "target tip position p_d in the world frame {S_0}"),
              "Target tip position for the leader; repeated every 100 ms."),
        Frame("TrackerPosition", KIND_TRACKER_POSITION, 0, ID_TRACKER_POSITION,
              CLASSIC_LENGTH, KINEMATIC_PERIOD_MS, TRACKER, (leader, HOST),
              hdr + _vector3("Pos", WORLD_FRAC_BITS, Q24, "m",
                             "measured arm tip position p_N^0 in {S_0}"),
              "Tip tracker: world tip position. Sent with the same Counter as the "
              "TrackerOrientation frame of the same sample."),
        Frame("TrackerOrientation", KIND_TRACKER_ORIENTATION, 0, ID_TRACKER_ORIENTATION,
              CLASSIC_LENGTH, KINEMATIC_PERIOD_MS, TRACKER, (leader, HOST),
              hdr + _vector3("Quat", QUAT_FRAC_BITS, Q30, "",
                             "tip orientation R_tip in {S_0} as unit quaternion, w >= 0 "
                             "implied (w = sqrt(1 - x^2 - y^2 - z^2))"),
              "Tip tracker: world tip orientation. Same Counter as TrackerPosition."),
    ]
    for i in range(1, n_modules + 1):
        others = tuple(m for m in mods if m != module_node(i))
        frames.append(Frame(
            f"ModuleTip_{i:02d}", KIND_MODULE_TIP, i, ID_BASE_MODULE_TIP + i,
            FD_TIP_LENGTH if fd else CLASSIC_LENGTH, KINEMATIC_PERIOD_MS, module_node(i),
            others + (HOST,), hdr + _tip_signals(fd),
            f"Local tip position of module {i}, once per kinematic period."))
    for i in range(1, n_modules + 1):
        frames.append(Frame(
            f"FormationRef_{i:02d}", KIND_FORMATION_REF, i, ID_BASE_FORMATION_REF + i,
            CLASSIC_LENGTH, HOST_PERIOD_MS, HOST, mods,
            hdr + _vector3("Ref", TIP_FRAC_BITS, Q24, "m",
                           f"reference local tip p_{i},ref of module {i} in its base frame"),
            f"Formation reference of module {i}; any module j forms "
            f"z_ij,ref = p_i,ref - p_j,ref for any graph. Repeated every 100 ms."))
    frames += _addressing_frames(mods)
    for i in range(1, n_modules + 1):
        frames.append(Frame(
            f"ModuleStatus_{i:02d}", KIND_MODULE_STATUS, i, ID_BASE_MODULE_STATUS + i,
            CLASSIC_LENGTH, STATUS_PERIOD_MS, module_node(i), (HOST,), hdr + (
                _enum_signal("State", 12, 4, ((STATE_INIT, "INIT"), (STATE_STOPPED, "STOPPED"),
                                              (STATE_RUNNING, "RUNNING"), (STATE_HOLD, "HOLD"),
                                              (STATE_FAULT, "FAULT")), "module state"),
                _uint_signal("FaultFlags", 16, 8, "fault bits: " + ", ".join(
                    f"{b}={name}" for b, name, _ in FAULT_BITS)),
                _uint_signal("StaleNeighbours", 24, 6,
                             "number of neighbours whose tip data is stale",
                             maximum=MAX_MODULES - 1),
                _uint_signal("RejectedFrames", 30, 11,
                             "frames rejected by the receive checks, rolling mod 2048",
                             wraps=True),
                _uint_signal("LostFrames", 41, 11,
                             "frames lost (counter skips), rolling mod 2048", wraps=True),
                _uint_signal("LoopOverruns", 52, 8,
                             "control steps that missed their deadline, rolling mod 256",
                             wraps=True),
                _uint_signal("BootCount", 60, 4,
                             "power-ons of this module (non-volatile), rolling mod 16: "
                             "unchanged across a run means the module never restarted",
                             wraps=True),
            ), f"Heartbeat of module {i}."))
    frames = [replace(f, is_fd=fd) for f in frames]
    frames.sort(key=lambda f: f.can_id)
    profile = "CAN FD" if fd else "classic CAN 2.0A"
    return Bus("softarm_fd" if fd else "softarm", n_modules, fd, (HOST, TRACKER) + mods,
               tuple(frames), f"SoftArm-CAN arm bus, {profile}, {n_modules} modules")


def _addressing_frames(mods: tuple[str, ...]) -> list[Frame]:
    """AddrGrant and AddrClaim (firmware/addressing.py): sent by any module, heard by all."""
    hdr = _e2e_header()
    address = _uint_signal("Address", ADDR_ADDRESS_BIT, 7, "", minimum=1, maximum=MAX_MODULES)
    grant = Frame(
        "AddrGrant", KIND_ADDR_GRANT, 0, ID_ADDR_GRANT, CLASSIC_LENGTH, ADDRESSING_PERIOD_MS,
        mods[0], mods + (HOST,), hdr + (
            _uint_signal("Serial", ADDR_SERIAL_BIT, SERIAL_BITS,
                         "serial number the verdict is about (0 with OPEN)"),
            replace(address, comment="chain address the verdict is about: the sender's own "
                                     "address + 1 (OPEN, GRANTED), or the claimed one "
                                     "(REJECTED)"),
            _enum_signal("Verdict", ADDR_VERDICT_BIT, 2,
                         ((ADDR_OPEN, "OPEN"), (ADDR_GRANTED, "GRANTED"),
                          (ADDR_REJECTED, "REJECTED")),
                         "OPEN: the sender's chain line is enabled, the next module may claim "
                         "Address; GRANTED: the sender confirms Address to Serial; REJECTED: "
                         "the claim of Serial for Address is rejected"),
            _enum_signal("Reason", ADDR_REASON_BIT, 3,
                         ((ADDR_REASON_NONE, "NONE"), (ADDR_REASON_TAKEN, "TAKEN"),
                          (ADDR_REASON_NOT_ENABLED, "NOT_ENABLED"),
                          (ADDR_REASON_COLLISION, "COLLISION")),
                         "why a claim is rejected (NONE unless REJECTED)"),
        ), "Chain addressing: the answer of the module that holds the chain (the end of the "
           "addressed chain, or the holder of a claimed address). Repeated while its chain "
           "line waits for the next module's claim; sent once per claim it answers.",
        senders=mods, send_type="IfActive")
    claim = Frame(
        "AddrClaim", KIND_ADDR_CLAIM, 0, ID_ADDR_CLAIM, CLASSIC_LENGTH, ADDRESSING_PERIOD_MS,
        mods[0], mods + (HOST,), hdr + (
            _uint_signal("Serial", ADDR_SERIAL_BIT, SERIAL_BITS,
                         "serial number of the claiming module", minimum=1),
            replace(address, comment="chain address claimed"),
        ), "Chain addressing: a module whose chain line is enabled (or the base module, by "
           "its strap) claims the address offered to it. Repeated until answered.",
        senders=mods, send_type="IfActive")
    return [grant, claim]


def hil_bus(n_modules: int = DEFAULT_MODULES) -> Bus:
    """The simulator's plant I/O bus for ``n_modules`` modules (classic CAN, 8-byte frames)."""
    _check_n(n_modules)
    hdr = _e2e_header()
    frames: list[Frame] = []
    for i in range(1, n_modules + 1):
        me = module_node(i)
        frames.append(Frame(
            f"HilPressureCmd_{i:02d}", KIND_HIL_PRESSURE_CMD, i, ID_BASE_HIL_PRESSURE_CMD + i,
            CLASSIC_LENGTH, DYNAMIC_PERIOD_MS, me, (PLANT,), hdr + tuple(
                Signal(f"Pressure{c}", 12 + 17 * (c - 1), 17, False, PRESSURE_FRAC_BITS,
                       KPA_Q16, PRESSURE_MIN_KPA, PRESSURE_MAX_KPA, "kPa",
                       f"gauge pressure command of chamber {c} "
                       f"(at {120 * (c - 1)} deg)")
                for c in (1, 2, 3)),
            f"Chamber pressure commands of module {i} to the plant (its DAC on a real arm)."))
        frames.append(Frame(
            f"HilTipPosition_{i:02d}", KIND_HIL_TIP_POSITION, i, ID_BASE_HIL_TIP_POSITION + i,
            CLASSIC_LENGTH, DYNAMIC_PERIOD_MS, PLANT, (me,),
            hdr + _vector3("Pos", TIP_FRAC_BITS, Q24, "m",
                           f"measured tip position of module {i} in its base frame"),
            f"Relative tip pose sensor of module {i}: position (its ADC on a real arm)."))
        frames.append(Frame(
            f"HilTipOrientation_{i:02d}", KIND_HIL_TIP_ORIENTATION, i,
            ID_BASE_HIL_TIP_ORIENTATION + i, CLASSIC_LENGTH, DYNAMIC_PERIOD_MS, PLANT, (me,),
            hdr + _vector3("Quat", QUAT_FRAC_BITS, Q30, "",
                           f"measured tip orientation of module {i} in its base frame, "
                           "unit quaternion, w >= 0 implied"),
            f"Relative tip pose sensor of module {i}: orientation. Same Counter as "
            f"HilTipPosition_{i:02d} of the same sample."))
        frames.append(Frame(
            f"HilGravity_{i:02d}", KIND_HIL_GRAVITY, i, ID_BASE_HIL_GRAVITY + i,
            CLASSIC_LENGTH, KINEMATIC_PERIOD_MS, PLANT, (me,),
            hdr + _vector3("Grav", GRAVITY_FRAC_BITS, Q24, "m/s^2",
                           f"gravity vector in the base frame of module {i} (IMU)"),
            f"IMU of module {i}: gravity in its base frame."))
    frames.sort(key=lambda f: f.can_id)
    return Bus(HIL_BUS_NAME, n_modules, False, (PLANT,) + _modules(n_modules), tuple(frames),
               f"SoftArm-CAN simulator plant I/O bus, {n_modules} modules")


#: (kind, ID base, per-module) of every frame kind, for ID -> (kind, module) decoding
ARM_ID_MAP: tuple[tuple[int, int, bool], ...] = (
    (KIND_HOST_COMMAND, ID_HOST_COMMAND, False),
    (KIND_HOST_TARGET, ID_HOST_TARGET, False),
    (KIND_TRACKER_POSITION, ID_TRACKER_POSITION, False),
    (KIND_TRACKER_ORIENTATION, ID_TRACKER_ORIENTATION, False),
    (KIND_MODULE_TIP, ID_BASE_MODULE_TIP, True),
    (KIND_FORMATION_REF, ID_BASE_FORMATION_REF, True),
    (KIND_ADDR_GRANT, ID_ADDR_GRANT, False),
    (KIND_ADDR_CLAIM, ID_ADDR_CLAIM, False),
    (KIND_MODULE_STATUS, ID_BASE_MODULE_STATUS, True),
)
HIL_ID_MAP: tuple[tuple[int, int, bool], ...] = (
    (KIND_HIL_PRESSURE_CMD, ID_BASE_HIL_PRESSURE_CMD, True),
    (KIND_HIL_TIP_POSITION, ID_BASE_HIL_TIP_POSITION, True),
    (KIND_HIL_TIP_ORIENTATION, ID_BASE_HIL_TIP_ORIENTATION, True),
    (KIND_HIL_GRAVITY, ID_BASE_HIL_GRAVITY, True),
)


def decode_id(can_id: int, hil: bool = False) -> tuple[int, int]:
    """Protocol-wide ID decoding: (kind, module index) or (0, 0) if the ID is not allocated.

    Module indexes 1..MAX_MODULES are recognised whatever the configured N (init-time helper).
    """
    for kind, base, per_module in HIL_ID_MAP if hil else ARM_ID_MAP:
        if not per_module and can_id == base:
            return kind, 0
        if per_module and base < can_id <= base + MAX_MODULES:
            return kind, can_id - base
    return 0, 0
