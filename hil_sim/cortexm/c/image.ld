/* The emulator's memory map: flash at 0, RAM at 0x20000000 (sizes generous, so that the size
 * table reports what a module needs rather than failing the link); the stack lives above the
 * RAM image (hil_sim/cortexm/emulator.py). */
MEMORY
{
    FLASH (rx) : ORIGIN = 0x00000000, LENGTH = 1024K
    RAM (rwx)  : ORIGIN = 0x20000000, LENGTH = 1024K
}

SECTIONS
{
    .text : { *(.text*) } > FLASH
    .rodata : { . = ALIGN(8); *(.rodata*) } > FLASH
    .data : { . = ALIGN(8); *(.data*) } > RAM AT > FLASH
    .bss (NOLOAD) : { . = ALIGN(8); *(.bss*) *(COMMON) } > RAM
    /DISCARD/ : { *(.ARM.exidx*) *(.ARM.extab*) *(.comment) }
}
