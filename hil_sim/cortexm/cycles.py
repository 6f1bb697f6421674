"""Clock cycles of ARMv6-M code on a Cortex-M0+ behind a flash with wait states: the cycle
model of the Cortex-M table (docs/porting.md, "CPU load model").

The core's cycles are those of the Cortex-M0+ Technical Reference Manual (ARM DDI 0484C,
Table 3.1, zero wait states): 1 for ALU, shift, compare, extend and multiply instructions (the
single-cycle multiplier of the SAMD21, STM32G0/L0 and RP2040); 2 for every load and store
(no single-cycle I/O port access in the firmware); 1 + N for LDM, STM, PUSH and POP of N
registers, 3 + N for a POP that loads the PC; a conditional branch 1 not taken and 2 taken, B,
BX, BLX and a MOV or ADD to the PC 2, BL 3; MRS, MSR and the barriers 3.

The memory system is a part like the SAMD21 or STM32G0 at 48 MHz: code and constants in a
flash of ``wait_states`` wait states (1 at 48 MHz), read 32 bits (two 16-bit instructions) per
access, no cache; RAM without wait states; one AHB-Lite port for fetches and data (the M0+ is a
von Neumann core). Per translated block (straight code ending at a branch):

    cycles = max(core cycles, bus cycles) + WS per control transfer + WS per flash data read

with bus cycles = (1 + WS) per 32-bit fetch word the block spans + 1 per RAM data transfer:
sequential code fetches two instructions per flash access, so a wait state costs only where
the bus, not the core, is the limit; a taken branch refills the pipeline from flash (one more
wait state than the manual's zero-wait count), and a load from flash (a literal pool, a
const table) waits too. Both are counted as they happen: the taken branch from the next
block's address, the flash reads by the emulator's memory hook.
"""

from __future__ import annotations

from dataclasses import dataclass

#: how the last instruction of a block leaves it
FALLS_THROUGH = 0
CONDITIONAL = 1  # B<cond>: taken (1 more cycle and a refill) or not, seen at the next block
JUMPS = 2  # B, BL, BX, BLX, POP {.., pc}, MOV/ADD pc: always a transfer (cycles in the TRM's)

#: an exception's entry (the TRM's 15-cycle latency) and return (assumed as long: 8 words
#: unstacked and a refill), plus a wait state each for the vector fetch and the two refills
EXCEPTION_CYCLES = 15 + 15


@dataclass(frozen=True)
class BlockTiming:
    """The static timing of one translated block: core cycles at zero wait states (a
    conditional branch at its end counted not taken), the 32-bit words it spans, the data
    transfers it makes, and how it ends."""

    core_cycles: int
    fetch_words: int
    data_transfers: int
    ends: int

    def cycles(self, wait_states: int) -> int:
        """Cycles of the block behind ``wait_states`` (control transfers and flash reads
        apart)."""
        bus = (1 + wait_states) * self.fetch_words + self.data_transfers
        return max(self.core_cycles, bus)


def _registers(bits: int) -> int:
    return bin(bits & 0xFF).count("1")


def instruction_timing(first: int, second: int | None) -> tuple[int, int, int, int]:
    """(core cycles, data transfers, byte length, how it ends) of the ARMv6-M instruction
    whose first halfword is ``first`` (``second``: the next halfword, for a 32-bit one)."""
    top5 = first >> 11
    if top5 in (0b11101, 0b11110, 0b11111):  # 32-bit: BL, or MRS / MSR / DMB / DSB / ISB
        is_bl = top5 == 0b11110 and second is not None and (second >> 14) == 0b11 \
            and (second >> 12) & 1
        return (3, 0, 4, JUMPS) if is_bl else (3, 0, 4, FALLS_THROUGH)
    if first >> 10 == 0b010001:  # special data processing, branch and exchange
        op = (first >> 8) & 0b11
        if op == 0b11:  # BX / BLX
            return 2, 0, 2, JUMPS
        rd = (first & 0b111) | ((first >> 4) & 0b1000)
        if op != 0b01 and rd == 15:  # ADD / MOV to the PC
            return 2, 0, 2, JUMPS
        return 1, 0, 2, FALLS_THROUGH
    if first >> 11 == 0b01001 or first >> 12 in (0b0101, 0b0110, 0b0111, 0b1000, 0b1001):
        return 2, 1, 2, FALLS_THROUGH  # loads and stores: literal, register, immediate, SP
    if first >> 12 == 0b1100:  # STM / LDM
        n = _registers(first)
        return 1 + n, n, 2, FALLS_THROUGH
    if first >> 9 == 0b1011010:  # PUSH {..., lr}
        n = _registers(first) + ((first >> 8) & 1)
        return 1 + n, n, 2, FALLS_THROUGH
    if first >> 9 == 0b1011110:  # POP {..., pc}
        n = _registers(first)
        if (first >> 8) & 1:
            return 3 + n, n + 1, 2, JUMPS
        return 1 + n, n, 2, FALLS_THROUGH
    if first >> 12 == 0b1101:  # B<cond>, UDF, SVC
        cond = (first >> 8) & 0xF
        return (1, 0, 2, CONDITIONAL) if cond < 0b1110 else (1, 0, 2, FALLS_THROUGH)
    if top5 == 0b11100:  # B
        return 2, 0, 2, JUMPS
    return 1, 0, 2, FALLS_THROUGH  # shifts, add/sub/mov/cmp, ALU, MULS, ADR, extend, hints


def block_timing(address: int, code: bytes) -> BlockTiming:
    """The static timing of the block of ``code`` that starts at ``address``."""
    core = transfers = 0
    ends = FALLS_THROUGH
    at = 0
    while at + 1 < len(code):
        first = int.from_bytes(code[at:at + 2], "little")
        second = int.from_bytes(code[at + 2:at + 4], "little") if at + 3 < len(code) else None
        cycles, data, length, ends = instruction_timing(first, second)
        core += cycles
        transfers += data
        at += length
    words = (address + len(code) - 1) // 4 - address // 4 + 1 if code else 0
    return BlockTiming(core, words, transfers, ends)
