"""A linked firmware image run on an emulated Cortex-M core (the unicorn engine: Thumb-1 for
the M0+, ARMv6-M, as QEMU's Cortex-M0 model; Thumb-2 for the M4F).

``Emulator.call(function, *args)`` calls a firmware function as the AAPCS says (r0..r3, the
rest on the stack, the return address a trap just past the image) and returns r0. Each call
records how many instructions ran (counted per translated block: a Thumb instruction whose
first halfword is 0b11101/0b11110/0b11111... is 32 bits, every other 16) and how deep the
stack went (the stack is painted with 0xA5 before the call and scanned after it, the way a
watermark is measured on a part). On the M0+ each call also records its clock cycles behind
a 1-wait-state flash (hil_sim/cortexm/cycles.py: the TRM's cycles per instruction, the taken
branches seen from the next block's address, the flash data reads from a memory hook).
Interrupts are modelled by ``run_until`` (stop a call after k instructions) and ``interrupt``
(push the 8-word exception frame the core stacks, run a handler on the same stack, restore the
interrupted context), see hil_sim/cortexm/preempt.py.
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import unicorn
from unicorn import arm_const as arm

from hil_sim.cortexm import cycles as timing
from hil_sim.cortexm import elf
from hil_sim.cortexm.toolchain import TARGETS

FLASH_BASE = 0x0000_0000
FLASH_SIZE = 0x0010_0000
RAM_BASE = 0x2000_0000
RAM_SIZE = 0x0010_0000
STACK_TOP = RAM_BASE + RAM_SIZE
#: the painted part of the stack; a call that goes deeper fails
STACK_PAINT = 0x1000
#: a call returns here (in flash, beyond any image): the emulator stops on it
RETURN_TRAP = FLASH_BASE + FLASH_SIZE - 0x100
PAINT = 0xA5
#: a call that runs longer has run away
MAX_INSTRUCTIONS = 1 << 28
#: the core's exception frame: r0-r3, r12, lr, pc, xPSR (no FPU context: the firmware has no
#: float, so an M4F never sets CONTROL.FPCA and stacks no S registers)
EXCEPTION_FRAME_BYTES = 32
#: flash wait states of the cycle model's 48 MHz M0+ part (SAMD21, STM32G0: 1 above 24 MHz)
FLASH_WAIT_STATES = 1
_ARGS = (arm.UC_ARM_REG_R0, arm.UC_ARM_REG_R1, arm.UC_ARM_REG_R2, arm.UC_ARM_REG_R3)


class EmulatorError(RuntimeError):
    """The emulated call faulted, ran away or overflowed the painted stack."""


def instruction_lengths(code: bytes) -> list[int]:
    """Byte lengths (2 or 4) of the Thumb instructions that make up ``code``."""
    lengths = []
    at = 0
    while at + 1 < len(code):
        top = code[at + 1] >> 3
        step = 4 if top in (0b11101, 0b11110, 0b11111) else 2
        lengths.append(step)
        at += step
    return lengths


class Emulator:
    """One image on one core (``key`` of hil_sim.cortexm.toolchain.TARGETS)."""

    def __init__(self, elf_path: Path, key: str) -> None:
        self.image = elf.read(elf_path)
        self.target = TARGETS[key]
        uc = unicorn.Uc(unicorn.UC_ARCH_ARM, unicorn.UC_MODE_THUMB | unicorn.UC_MODE_MCLASS)
        uc.ctl_set_cpu_model(getattr(arm, self.target.unicorn_cpu))
        uc.mem_map(FLASH_BASE, FLASH_SIZE, unicorn.UC_PROT_READ | unicorn.UC_PROT_EXEC)
        uc.mem_map(RAM_BASE, RAM_SIZE, unicorn.UC_PROT_READ | unicorn.UC_PROT_WRITE)
        for seg in self.image.segments:
            uc.mem_write(seg.address, seg.data + bytes(seg.size - len(seg.data)))
        uc.mem_write(RETURN_TRAP, b"\x00\xbe" * 8)  # bkpt: never executed, the stop address
        self.uc = uc
        self._block_len: dict[int, int] = {}
        #: executions of each translated block (start address -> count) since reset_profile
        self.blocks: Counter[int] = Counter()
        self.instructions = 0
        #: clock cycles since the call began (M0+ only: None on a core without the model)
        self.cycles: int | None = 0 if key == "m0plus" else None
        self._timing: dict[int, timing.BlockTiming] = {}
        self._last_block: tuple[int, int] | None = None  # (fall-through address, how it ends)
        self.stack_bytes = 0
        self._hook: int | None = None
        self._flash_hook: int | None = None
        self.counting = True

    @property
    def counting(self) -> bool:
        """Whether executed instructions are counted (a Python call per translated block:
        off for long runs that need no count, such as the preemption trials)."""
        return self._hook is not None

    @counting.setter
    def counting(self, on: bool) -> None:
        if on and self._hook is None:
            self._hook = self.uc.hook_add(unicorn.UC_HOOK_BLOCK, self._on_block)
            if self.cycles is not None:
                self._flash_hook = self.uc.hook_add(unicorn.UC_HOOK_MEM_READ,
                                                    self._on_flash_read, begin=FLASH_BASE,
                                                    end=FLASH_BASE + FLASH_SIZE - 1)
        elif not on and self._hook is not None:
            self.uc.hook_del(self._hook)
            self._hook = None
            if self._flash_hook is not None:
                self.uc.hook_del(self._flash_hook)
                self._flash_hook = None

    # --- memory -------------------------------------------------------------------------
    def address(self, symbol: str) -> int:
        """Address of a symbol of the image; KeyError names it."""
        try:
            return self.image.symbols[symbol].address
        except KeyError:
            raise KeyError(f"the image has no symbol {symbol!r}") from None

    def read(self, symbol: str) -> bytes:
        """The bytes of a data symbol."""
        sym = self.image.symbols[symbol]
        return bytes(self.uc.mem_read(sym.address, sym.size))

    def read_u32(self, address: int) -> int:
        return int.from_bytes(self.uc.mem_read(address, 4), "little")

    def ram_end(self) -> int:
        """End of the image's RAM (initialised data and bss)."""
        return max(seg.address + seg.size for seg in self.image.segments
                   if seg.address >= RAM_BASE)

    def ram(self) -> bytes:
        """The image's RAM contents (data and bss, not the stack)."""
        return bytes(self.uc.mem_read(RAM_BASE, self.ram_end() - RAM_BASE))

    def restore_ram(self, ram: bytes) -> None:
        """Put back RAM contents taken with :meth:`ram`."""
        self.uc.mem_write(RAM_BASE, ram)

    def context(self) -> object:
        """The core's registers (to come back to after an interrupt)."""
        return self.uc.context_save()

    def restore_context(self, context: object) -> None:
        self.uc.context_restore(context)

    @property
    def sp(self) -> int:
        return self.uc.reg_read(arm.UC_ARM_REG_SP)

    # --- calls --------------------------------------------------------------------------
    def _on_block(self, uc: unicorn.Uc, address: int, size: int, _data: object) -> None:
        n = self._block_len.get(address)
        if n is None:
            n = len(instruction_lengths(bytes(uc.mem_read(address, size))))
            self._block_len[address] = n
        self.instructions += n
        self.blocks[address] += 1
        if self.cycles is not None:
            self._count_cycles(uc, address, size)

    def _count_cycles(self, uc: unicorn.Uc, address: int, size: int) -> None:
        block = self._timing.get(address)
        if block is None:
            block = timing.block_timing(address, bytes(uc.mem_read(address, size)))
            self._timing[address] = block
        cycles = block.cycles(FLASH_WAIT_STATES)
        if self._last_block is not None:
            fall_through, ends = self._last_block
            if ends == timing.CONDITIONAL and address != fall_through:
                cycles += 1 + FLASH_WAIT_STATES  # taken: the TRM's second cycle, a refill
        if block.ends == timing.JUMPS:
            cycles += FLASH_WAIT_STATES  # the refill at the target
        self.cycles += cycles
        self._last_block = (address + size, block.ends)

    def _on_flash_read(self, _uc: unicorn.Uc, _access: int, _address: int, _size: int,
                       _value: int, _data: object) -> None:
        self.cycles += FLASH_WAIT_STATES

    def block_instructions(self, address: int) -> int:
        """Instructions of the translated block that starts at ``address``."""
        return self._block_len[address]

    def paint(self, below: int = STACK_TOP) -> None:
        """Paint the stack below ``below`` (the watermark's start)."""
        low = STACK_TOP - STACK_PAINT
        self.uc.mem_write(low, bytes([PAINT]) * (below - low))

    def deepest(self) -> int:
        """Deepest stack [bytes below STACK_TOP] written since the last paint."""
        low = STACK_TOP - STACK_PAINT
        painted = bytes(self.uc.mem_read(low, STACK_PAINT))
        untouched = len(painted) - len(painted.lstrip(bytes([PAINT])))
        if untouched == 0:
            raise EmulatorError(f"the call used more than the {STACK_PAINT} painted bytes")
        return STACK_TOP - (low + untouched)

    def prepare(self, function: str, args: tuple[int, ...], sp: int = STACK_TOP) -> None:
        """Set up the registers and stack for a call of ``function`` from stack pointer ``sp``."""
        uc = self.uc
        stacked = list(args[4:])
        sp -= 4 * len(stacked)
        sp &= ~7
        for k, value in enumerate(stacked):
            uc.mem_write(sp + 4 * k, (value & 0xFFFFFFFF).to_bytes(4, "little"))
        for reg, value in zip(_ARGS, args[:4], strict=False):
            uc.reg_write(reg, value & 0xFFFFFFFF)
        uc.reg_write(arm.UC_ARM_REG_SP, sp)
        uc.reg_write(arm.UC_ARM_REG_LR, RETURN_TRAP | 1)
        uc.reg_write(arm.UC_ARM_REG_PC, self.address(function) | 1)

    def resume(self, count: int = 0) -> bool:
        """Run from the current PC: to the return trap, or ``count`` instructions if > 0;
        True if the call returned. Every run passes a count (MAX_INSTRUCTIONS by default):
        unicorn instruments a translated block for counting only when it is translated under
        a count, so one run without would leave blocks that later counts run past."""
        pc = self.uc.reg_read(arm.UC_ARM_REG_PC)
        try:
            self.uc.emu_start(pc | 1, RETURN_TRAP, count=count or MAX_INSTRUCTIONS)
        except unicorn.UcError as exc:
            raise EmulatorError(f"fault at 0x{self.uc.reg_read(arm.UC_ARM_REG_PC):08x}: "
                                f"{exc}") from None
        return self.uc.reg_read(arm.UC_ARM_REG_PC) & ~1 == RETURN_TRAP

    def call(self, function: str, *args: int) -> int:
        """Call ``function``; its r0 (unsigned 32-bit). Sets ``instructions``, ``cycles`` (M0+)
        and ``stack_bytes`` (deepest stack of the call, the stacked arguments included)."""
        self.paint(STACK_TOP)
        self.instructions = 0
        if self.cycles is not None:
            self.cycles = 0
            self._last_block = None
        self.prepare(function, args)
        if not self.resume():
            raise EmulatorError(f"{function} ran more than {MAX_INSTRUCTIONS} instructions")
        self.stack_bytes = self.deepest()
        return self.uc.reg_read(arm.UC_ARM_REG_R0)
