"""The M0+ cycle model of the Cortex-M table (hil_sim/cortexm/cycles.py): each instruction
class costs the cycles of the Cortex-M0+ TRM (ARM DDI 0484C, Table 3.1), and on the emulated
core the dynamic parts are seen as they happen: a taken branch costs its second cycle and a
refill wait state, a load from flash one wait state more than one from RAM, and code fetched
faster than the 1-wait-state flash delivers it waits for the bus."""

from __future__ import annotations

import pytest
from cortexm_checks import m0plus_image

from hil_sim.cortexm.cycles import (
    CONDITIONAL,
    FALLS_THROUGH,
    JUMPS,
    BlockTiming,
    block_timing,
    instruction_timing,
)

#: (encoding from arm-none-eabi-as -mcpu=cortex-m0plus, its text, TRM cycles, data
#: transfers, bytes, how it ends)
ENCODINGS = [
    ((0x2001,), "movs r0, #1", 1, 0, 2, FALLS_THROUGH),
    ((0x6808,), "ldr r0, [r1, #0]", 2, 1, 2, FALLS_THROUGH),
    ((0x5888,), "ldr r0, [r1, r2]", 2, 1, 2, FALLS_THROUGH),
    ((0x9001,), "str r0, [sp, #4]", 2, 1, 2, FALLS_THROUGH),
    ((0x480B,), "ldr r0, [pc, #44]", 2, 1, 2, FALLS_THROUGH),
    ((0xB510,), "push {r4, lr}", 3, 2, 2, FALLS_THROUGH),
    ((0xBD10,), "pop {r4, pc}", 4, 2, 2, JUMPS),
    ((0xBC30,), "pop {r4, r5}", 3, 2, 2, FALLS_THROUGH),
    ((0xC806,), "ldmia r0!, {r1, r2}", 3, 2, 2, FALLS_THROUGH),
    ((0xC00E,), "stmia r0!, {r1, r2, r3}", 4, 3, 2, FALLS_THROUGH),
    ((0xD1FE,), "bne.n", 1, 0, 2, CONDITIONAL),
    ((0xE7FE,), "b.n", 2, 0, 2, JUMPS),
    ((0xF7FF, 0xFFFE), "bl", 3, 0, 4, JUMPS),
    ((0x4770,), "bx lr", 2, 0, 2, JUMPS),
    ((0x4798,), "blx r3", 2, 0, 2, JUMPS),
    ((0x4687,), "mov pc, r0", 2, 0, 2, JUMPS),
    ((0x448F,), "add pc, r1", 2, 0, 2, JUMPS),
    ((0x45C8,), "cmp r8, r9", 1, 0, 2, FALLS_THROUGH),
    ((0x4348,), "muls r0, r1", 1, 0, 2, FALLS_THROUGH),
    ((0x46C8,), "mov r8, r9", 1, 0, 2, FALLS_THROUGH),
    ((0xF3BF, 0x8F5F), "dmb sy", 3, 0, 4, FALLS_THROUGH),
    ((0xF3EF, 0x8010), "mrs r0, PRIMASK", 3, 0, 4, FALLS_THROUGH),
    ((0xB672,), "cpsid i", 1, 0, 2, FALLS_THROUGH),
    ((0xDF00,), "svc 0", 1, 0, 2, FALLS_THROUGH),
]


@pytest.mark.parametrize(("words", "text", "cycles", "transfers", "length", "ends"), ENCODINGS,
                         ids=[e[1] for e in ENCODINGS])
def test_each_instruction_class_costs_the_trm_cycles(words, text, cycles, transfers, length,
                                                      ends):
    second = words[1] if len(words) > 1 else None
    assert instruction_timing(words[0], second) == (cycles, transfers, length, ends), text


def test_a_block_sums_its_instructions_and_counts_the_words_it_spans():
    code = b"".join(w.to_bytes(2, "little") for w in (0x2001, 0x6808, 0xB510, 0xD1FE))
    aligned = block_timing(0x100, code)  # 8 bytes from a word boundary: 2 words
    assert aligned == BlockTiming(1 + 2 + 3 + 1, 2, 1 + 2, CONDITIONAL)
    assert block_timing(0x102, code).fetch_words == 3  # the same bytes across 3 words
    # 1 wait state: 7 core cycles against 2 words x 2 + 3 transfers = 7 bus cycles
    assert aligned.cycles(1) == 7
    assert aligned.cycles(3) == 4 * 2 + 3  # a slower flash: the bus is the limit


LOOP_C = r"""
#include <stdint.h>
const uint32_t cycle_table[1] = {7u};
uint32_t cycle_ram[1] = {9u};
__attribute__((naked)) uint32_t cycle_loop(uint32_t n __attribute__((unused)))
{
    __asm volatile(".syntax unified\nmovs r1, #0\n1: adds r1, r1, #1\ncmp r1, r0\nbne 1b\n"
                   "movs r0, r1\nbx lr\n");
}
__attribute__((naked)) uint32_t cycle_flash_read(void)
{
    __asm volatile(".syntax unified\nldr r2, =cycle_table\nldr r0, [r2]\nbx lr\n.ltorg\n");
}
__attribute__((naked)) uint32_t cycle_ram_read(void)
{
    __asm volatile(".syntax unified\nldr r2, =cycle_ram\nldr r0, [r2]\nbx lr\n.ltorg\n");
}
"""


@pytest.fixture(scope="module")
def m0plus(tmp_path_factory):
    return m0plus_image(tmp_path_factory, "cycles", LOOP_C,
                        ("cycle_loop", "cycle_flash_read", "cycle_ram_read"))


def test_each_taken_branch_costs_its_second_cycle_a_refill_and_the_bus(m0plus):
    counts = []
    for n in (1, 2, 5, 40):
        assert m0plus.call("cycle_loop", n) == n
        counts.append((m0plus.instructions, m0plus.cycles))
    (i1, c1), (i2, c2), (i5, c5), (i40, c40) = counts
    assert i2 - i1 == 3 and i40 - i5 == 35 * 3  # adds, cmp, bne per round
    # per round: 3 TRM cycles, the taken bne's second cycle and refill wait state, and one
    # bus cycle (the 6-byte loop spans two 32-bit words, 2 cycles each behind 1 wait state)
    assert c2 - c1 == 6
    assert c40 - c5 == 35 * 6


def test_a_load_from_flash_waits_one_state_more_than_from_ram(m0plus):
    assert m0plus.call("cycle_flash_read") == 7
    flash = m0plus.cycles
    assert m0plus.call("cycle_ram_read") == 9
    assert m0plus.instructions == 3
    assert flash - m0plus.cycles == 1
