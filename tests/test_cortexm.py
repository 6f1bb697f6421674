"""The C firmware on emulated Cortex-M0+ and Cortex-M4F cores (hil_sim/cortexm): it builds
with the strict warnings for both, a recorded control period replays with the host build's
frames and final state byte for byte, its instruction counts behave as the code says, and
interrupts at random instruction boundaries change no outcome. The full table and 10^4
preemption trials per core are bench/cortexm_table.py's job."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from cortexm_checks import missing

from hil_sim.cortexm import toolchain

needs = missing()
if needs and os.environ.get("CI") == "true":
    pytest.fail(f"the Cortex-M tests are required under CI: {needs}", pytrace=False)
pytestmark = pytest.mark.skipif(needs is not None, reason=str(needs))

CORES = tuple(toolchain.TARGETS)


@pytest.fixture(scope="module")
def periods():
    """Recorded periods by (modules, index, strategy, law), recorded once."""
    from hil_sim.cortexm import workload
    cache: dict[tuple[int, int, str, str], workload.Period] = {}

    def get(modules: int, index: int, strategy: str = "consensus",
            law: str = "default") -> workload.Period:
        key = (modules, index, strategy, law)
        if key not in cache:
            cache[key] = workload.record(workload.Arm(modules=modules, index=index,
                                                      strategy=strategy, law=law))
        return cache[key]
    return get


@pytest.mark.parametrize("key", CORES)
def test_the_firmware_cross_builds_warning_free(key):
    library = toolchain.firmware_library(key)  # -Werror with the host's strict set
    assert library.stat().st_size > 0


#: issue 16's targets for one module's image at N_MAX = 64 [bytes]
FLASH_MAX = 32 * 1024
STATE_MAX = 8 * 1024


def test_the_m0plus_image_of_the_64_module_leader_fits_32_kib_flash_and_8_kib_state(tmp_path):
    """The flash (.text + .rodata) of the M0+ image of a 64-module arm's leader (its receive
    tables are the largest), as bench/cortexm_table.py measures it (replay.leader_image), is
    at most 32 KiB, and its module state (struct module_node, the RAM the node owns) at most
    8 KiB; the M4F's image is smaller (Thumb-2, a divider and a 32x32->64 multiply)."""
    from hil_sim.cortexm import elf as elf_reader
    from hil_sim.cortexm import replay
    flash = {}
    for key in CORES:
        elf = replay.leader_image(64, key, tmp_path)
        sizes = toolchain.section_sizes(elf)
        flash[key] = sizes[".text"] + sizes[".rodata"]
        state = elf_reader.read(elf).symbols["node"].size
        assert 0 < state <= STATE_MAX, (key, state)
    assert flash["m4f"] < flash["m0plus"] <= FLASH_MAX, flash


#: what SOFTARM_TOPOLOGY (the run-time topology change, docs/porting.md "Topologies") may add
#: to the 64-module leader's flash on either core [bytes]
TOPOLOGY_FLASH_MAX = 1536


def test_the_topology_build_adds_at_most_1_5_kib_and_the_m4f_image_still_fits(tmp_path):
    """The 64-module leader's image built with -DSOFTARM_TOPOLOGY=1 against the default one:
    its flash grows on both cores, by at most TOPOLOGY_FLASH_MAX (the change's code: the
    table of other sizes is a run's, not in this image), the M4F's stays within 32 KiB (the
    M0+'s does not: why the option is off by default), and its state by a few bytes."""
    from hil_sim.cortexm import elf as elf_reader
    from hil_sim.cortexm import replay
    grown = {}
    for key in CORES:
        sizes, states = [], []
        for options in ((), ("-DSOFTARM_TOPOLOGY=1",)):
            elf = replay.leader_image(64, key, tmp_path, options)
            section = toolchain.section_sizes(elf)
            sizes.append(section[".text"] + section[".rodata"])
            states.append(elf_reader.read(elf).symbols["node"].size)
        grown[key] = sizes[1] - sizes[0]
        assert 0 < grown[key] <= TOPOLOGY_FLASH_MAX, (key, sizes)
        assert 0 < states[1] - states[0] <= 16, (key, states)
        if key == "m4f":
            assert sizes[1] <= FLASH_MAX, sizes
    print(f"SOFTARM_TOPOLOGY adds {grown} bytes of flash")


@pytest.mark.parametrize("key", CORES)
@pytest.mark.parametrize("modules, index, strategy", [(3, 3, "consensus"), (3, 1, "bipartite"),
                                                      (5, 5, "formation"), (5, 2, "formation")])
def test_a_period_on_the_core_matches_the_host_build(key, modules, index, strategy, periods,
                                                     tmp_path: Path):
    from hil_sim.cortexm import replay
    period = periods(modules, index, strategy)
    result = replay.replay(period, key, tmp_path, "period")
    assert result.sent == result.host_sent and result.sent, "the core sent other frames"
    assert result.state_equal, "the core's final node state differs from the host build's"
    functions = {c.function for c in result.costs}
    assert {"node_kinematic_task", "node_dynamic_task", "node_on_hil_frame"} <= functions


def test_a_corrupted_core_state_is_seen(periods, tmp_path: Path):
    """The byte comparison can fail: one flipped bit in the core's node is a difference."""
    from hil_sim.cortexm import replay
    period = periods(3, 3)
    core = replay.NodeOnCore(replay.build(period, "m0plus", tmp_path, "flip"), "m0plus")
    for call in period.calls:
        core.call(call)
    good = core.state()
    core.emu.uc.mem_write(core.node + 100, bytes([good[100] ^ 1]))
    assert core.state() != good


def test_the_m0plus_image_holds_no_thumb2_only_instruction(periods, tmp_path: Path):
    """The M0+ build runs on unicorn's ARMv6-M core (a Thumb-2-only instruction would fault),
    and it is longer than the M4F's: no 64-bit multiply, no divide, no IT blocks."""
    from hil_sim.cortexm import replay
    period = periods(3, 3)
    counts = {}
    for key in CORES:
        result = replay.replay(period, key, tmp_path, f"isa_{key}")
        counts[key] = sum(c.instructions for c in result.costs)
    assert counts["m0plus"] > 1.5 * counts["m4f"]


def test_the_m0plus_cycle_model_counts_every_call_of_a_period(periods, tmp_path: Path):
    """On the M0+ every call of a recorded period gets its cycles (hil_sim/cortexm/cycles.py):
    more than its instructions (loads, stores, calls and taken branches take 2 or more, and
    the flash waits), less than 3 per instruction; the period's sum (K, D, R) adds each
    call's exception entry and return. The M4F has no cycle model (its load is at the CPI
    bound)."""
    from hil_sim.cortexm import replay
    from hil_sim.cortexm.cycles import EXCEPTION_CYCLES
    period = periods(3, 3)
    result = replay.replay(period, "m0plus", tmp_path, "cycles_m0plus")
    assert result.matches_host
    for cost in result.costs:
        assert cost.instructions < cost.cycles < 3 * cost.instructions, cost
    row = replay.period_cost(period, "m0plus", tmp_path, "cycles_row")
    counted = [c for c in result.costs if c.function in replay.PERIOD_FUNCTIONS
               or c.function.startswith("node_on_")]
    assert row.cycles == sum(c.cycles + EXCEPTION_CYCLES for c in counted)
    assert 1.2 < row.cycles / row.instructions < 2.5
    assert replay.period_cost(period, "m4f", tmp_path, "cycles_m4f").cycles is None


def test_follower_kinematic_cost_is_flat_in_n_and_the_leaders_grows(periods, tmp_path: Path):
    """The follower's kinematic task walks its neighbours only (the default star: the
    leader), so its cost holds within the issue's +-10 % from N = 2 to 16 on the M4F; the
    leader models the whole arm (family Jacobian over N modules) and reads every module's
    reference, so it grows."""
    from hil_sim.cortexm import replay

    def k(modules: int, index: int) -> int:
        result = replay.replay(periods(modules, index), "m4f", tmp_path, f"k{modules}_{index}")
        return sum(c.instructions for c in result.costs if c.function == "node_kinematic_task")
    follower = k(16, 1) / k(2, 1)
    leader = k(16, 16) / k(2, 2)
    assert 0.9 <= follower <= 1.1 and leader > 1.5, (follower, leader)


@pytest.mark.parametrize("key", CORES)
def test_300_seeded_interrupt_boundaries_each_match_a_serial_order(key, periods, tmp_path: Path):
    from hil_sim.cortexm import preempt, replay
    period = periods(3, 3)
    core = replay.NodeOnCore(replay.build(period, key, tmp_path, "preempt"), key)
    trials = preempt.Preemption(core, period).run(300, seed=16)
    assert trials.trials == 300 and not trials.mismatches, trials.mismatches[:5]
    assert len(trials.orders) >= 2, "the trials never put the interrupts in different places"
    assert 0 < trials.deepest_stack < 4096


def nested_bound(period, key: str, folder: Path, name: str) -> tuple[int, dict[str, int]]:
    """The period's kinematic task at its deepest, preempted by the dynamic task at its
    deepest, preempted by the deepest receive handler, with both exception frames (8-byte
    aligned: up to 4 bytes more each) [bytes], and each entry point's deepest."""
    from hil_sim.cortexm import preempt, replay
    from hil_sim.cortexm.emulator import EXCEPTION_FRAME_BYTES
    result = replay.replay(period, key, folder, name)
    assert result.matches_host
    deepest: dict[str, int] = {}
    for cost in result.costs:
        deepest[cost.function] = max(deepest.get(cost.function, 0), cost.stack_bytes)
    return (deepest[preempt.KINEMATIC] + deepest[preempt.DYNAMIC]
            + max(deepest.get(f, 0) for f in preempt.FRAME_CALLS)
            + 2 * (EXCEPTION_FRAME_BYTES + 4)), deepest


#: the laws' deepest kinematic paths at N = 2: the consensus leader (family model and the
#: leader's 3x3 DLS), the paper law's leader (its 2x2 DLS in 128 bits) and follower, the
#: formation leader (warm start through the formation family model; its receive path, a
#: reference's guard, is the deepest)
NESTED = [(2, 2, "consensus", "default"), (2, 2, "consensus", "paper"),
          (2, 1, "consensus", "paper"), (2, 2, "formation", "default")]


@pytest.mark.parametrize("key", CORES)
@pytest.mark.parametrize("modules, index, strategy, law", NESTED)
def test_the_deepest_nested_stack_fits_1kb(key, modules, index, strategy, law, periods,
                                           tmp_path: Path):
    """Issue 16's stack target on both cores, for each law's deepest role: K + D + R at their
    deepest with both exception frames is at most 1 KB."""
    bound, deepest = nested_bound(periods(modules, index, strategy, law), key, tmp_path,
                                  "nested")
    assert bound <= 1024, (bound, deepest)


@pytest.mark.parametrize("key", CORES)
def test_preemption_trials_stay_within_the_nested_bound(key, periods, tmp_path: Path):
    """The sum bounds every preemption trial of the period (200 trials on the 2-module
    consensus leader)."""
    from hil_sim.cortexm import preempt, replay
    period = periods(2, 2)
    bound, _ = nested_bound(period, key, tmp_path, "nested")
    core = replay.NodeOnCore(replay.build(period, key, tmp_path, "nested_trials"), key)
    trials = preempt.Preemption(core, period).run(200, seed=1024)
    assert not trials.mismatches and 0 < trials.deepest_stack <= bound, (trials.deepest_stack,
                                                                         bound)


def test_the_preemption_check_sees_a_race(periods, tmp_path: Path):
    """Taking the 1 kHz task inside the kinematic task's masked section (as if the mask did
    nothing) produces outcomes that match no serial order: the check can fail."""
    from hil_sim.cortexm import preempt, replay
    period = periods(3, 3)
    core = replay.NodeOnCore(replay.build(period, "m4f", tmp_path, "race"), "m4f")
    trials = preempt.Preemption(core, period)
    start = trials.k1_length
    trials.serial(0)
    trials._masked = lambda: False  # from here the injector ignores the mask
    result = [trials.trial(k1, 1, 0) for k1 in range(max(1, start - 400), start - 1, 40)]
    assert any(order is None for order in result)


def test_a_frame_between_two_slot_reads_of_a_pair_changes_no_outcome(periods, tmp_path: Path):
    """The leader reads the tracker's position and rotation slots, the measurement the pose's,
    one after the other. Each copies both halves before it decides or stores anything, so a
    new half landing between the two copies (a receive interrupt) is the same run as that frame
    coming first; a version that stored the position before checking the rotation's counter
    failed here (a tip no serial order gives)."""
    from hil_sim.cortexm import preempt, replay
    period = periods(2, 2)
    core = replay.NodeOnCore(replay.build(period, "m4f", tmp_path, "pairs"), "m4f")
    trials = preempt.Preemption(core, period)
    ids = {0x020, 0x021, 0x202, 0x302}  # tracker position, rotation; the leader's pose halves
    halves = {trials.frames[k].can_id: k for k in range(len(trials.frames))
              if trials.frames[k].can_id in ids}
    assert set(halves) == ids, f"the period lacks some of {sorted(map(hex, ids))}"
    tracker = [trials.trial(k1, 1, halves[can_id]) for can_id in (0x020, 0x021)
               for k1 in range(1, trials.k_length, 29)]  # into the kinematic task
    # the measurement of a new sample: from just after a pose pair arrived (the first after
    # the period's first dynamic task), its halves' next frames land in the dynamic task
    first_dynamic = next(k for k, c in enumerate(period.calls) if c.function == "node_dynamic_task")
    pair_end = next(k for k in range(first_dynamic, len(period.calls))
                    if period.calls[k].can_id == 0x302) + 1
    measuring = preempt.Preemption(core, period, prefix=pair_end)
    frame_calls = [k for k, c in enumerate(period.calls) if c.function.startswith("node_on_")]
    later = {}  # each half's next frame (counter + 1: a later one would be a counter jump)
    for frame, k in enumerate(frame_calls):
        if k >= pair_end and period.calls[k].can_id in (0x202, 0x302):
            later.setdefault(period.calls[k].can_id, frame)
    pose = [measuring.trial(k1, 1, later[can_id]) for can_id in (0x202, 0x302)
            for k1 in range(1, measuring.k1_length + 8, 11)]  # into the masked measurement
    assert all(order is not None for order in tracker), "a tracker half made a torn tip"
    assert all(order is not None for order in pose), "a pose half made a torn measurement"


@pytest.mark.parametrize("key", CORES)
def test_the_centralized_baseline_runs_on_the_core_as_on_the_host(key, tmp_path: Path):
    """The baseline's structs hold no pointer, so the core's bytes and the host's compare
    directly after the same steps; its kinematic cost grows with N (the 3 x 3N Jacobian)."""
    from hil_sim import cfirmware
    from hil_sim.cortexm import baseline
    from hil_sim.cortexm.emulator import Emulator
    lib, ffi = cfirmware.load()
    costs = {}
    for n in (2, 8):
        cost = baseline.measure(n, key, tmp_path, steps=3)
        costs[n] = cost.kinematic
        elf = sorted(tmp_path.glob(f"central_{n}.{key}.elf"))[0]
        emu = Emulator(elf, key)
        host = ffi.new("struct central_kinematic_state *")
        ffi.memmove(host, emu.read("central_kin"), ffi.sizeof(host[0]))
        config = ffi.new("struct central_kinematic_config *")
        ffi.memmove(config, emu.read("central_kin_cfg"), ffi.sizeof(config[0]))
        for _ in range(3):
            assert emu.call("central_kinematic_step", emu.address("central_kin_cfg"),
                            emu.address("central_kin")) == 0
            assert lib.central_kinematic_step(config, host) == 0
        assert emu.read("central_kin") == bytes(ffi.buffer(host)), f"N = {n}"
    assert costs[8] > 3 * costs[2]


def test_softarm_image_writes_a_boot_image_a_port_compiles(tmp_path: Path):
    """`softarm image`: the boot image compiles for the M0+ under -Werror, its state is the
    RAM (.data, within 8 KB at N_MAX 64) and its tables are const (.rodata); bad options stop
    with exit 2 and write nothing."""
    import subprocess

    from hil_sim.cli import main
    out = tmp_path / "node_image.c"
    assert main(["image", "--modules", "5", "--index", "3", "--out", str(out)]) == 0
    obj = tmp_path / "node_image.o"
    subprocess.run([toolchain.GCC, *toolchain.TARGETS["m0plus"].flags, "-Os", *toolchain.STRICT,
                    f"-I{toolchain.cfirmware.C_DIR}", "-c", str(out), "-o", str(obj)],
                   check=True, capture_output=True)
    sizes = toolchain.section_sizes(obj)
    assert 0 < sizes[".data"] <= 8192 and sizes[".bss"] == 0
    assert 0 < sizes[".rodata"] <= 4096
    bad = tmp_path / "bad.c"
    assert main(["image", "--modules", "5", "--index", "6", "--out", str(bad)]) == 2
    assert not bad.exists()


def test_softarm_image_writes_the_topology_table_for_a_topology_build(tmp_path: Path):
    """`softarm image --topologies 6`: module 5 of 5 with the const entry of the 6-module arm
    (its config, slots and receive tables) compiles for the M0+ with -DSOFTARM_TOPOLOGY=1 and
    holds about 2 KB more const data than the boot image; a bad size stops with exit 2."""
    import subprocess

    from hil_sim.cli import main
    rodata = {}
    for name, extra in (("boot", []), ("grows", ["--topologies", "6"])):
        out = tmp_path / f"{name}.c"
        assert main(["image", "--modules", "5", "--index", "5", *extra, "--out", str(out)]) == 0
        obj = tmp_path / f"{name}.o"
        subprocess.run([toolchain.GCC, *toolchain.TARGETS["m0plus"].flags, "-Os",
                        *toolchain.STRICT, "-DSOFTARM_TOPOLOGY=1",
                        f"-I{toolchain.cfirmware.C_DIR}", "-c", str(out), "-o", str(obj)],
                       check=True, capture_output=True)
        rodata[name] = toolchain.section_sizes(obj)[".rodata"]
    assert "topology_6_arm_rx_tables" in (tmp_path / "grows.c").read_text()
    assert 2000 < rodata["grows"] - rodata["boot"] < 2300, rodata
    bad = tmp_path / "bad.c"
    assert main(["image", "--modules", "5", "--index", "5", "--topologies", "6,x",
                 "--out", str(bad)]) == 2
    assert not bad.exists()
