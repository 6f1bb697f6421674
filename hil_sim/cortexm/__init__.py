"""The C firmware on Cortex-M0+ and Cortex-M4F: cross-builds (toolchain), target memory images
generated from the host build's structs (image), an instruction-set emulator with instruction
counting and a stack watermark (emulator, elf), recorded control periods (workload) replayed
on a core against the host build (replay), and interrupts injected at random instruction
boundaries (preempt). bench/cortexm_table.py and bench/fig3_complexity.py use them."""
