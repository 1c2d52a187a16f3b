/* QEMU mps2-an386 (Cortex-M4): 4 MiB code memory at 0x00000000 (the vector table is read there),
 * RAM at 0x20000000 (256 KiB used here). The stack is painted at reset to measure its depth. */
MEMORY
{
  FLASH (rx)  : ORIGIN = 0x00000000, LENGTH = 4M
  RAM   (rwx) : ORIGIN = 0x20000000, LENGTH = 256K
}
ENTRY(Reset_Handler)
_stack_size = 16K;
SECTIONS
{
  .isr_vector : { KEEP(*(.isr_vector)) } > FLASH
  .text : { *(.text*) *(.glue_7) *(.glue_7t) } > FLASH
  .rodata : { *(.rodata*) } > FLASH
  .ARM.exidx : { *(.ARM.exidx*) } > FLASH
  _sidata = LOADADDR(.data);
  .data : { _sdata = .; *(.data*) _edata = .; } > RAM AT > FLASH
  .bss (NOLOAD) : { _sbss = .; *(.bss*) *(COMMON) _ebss = .; } > RAM
  .stack (NOLOAD) : { . = ALIGN(8); _sstack = .; . = . + _stack_size; _estack = .; } > RAM
  _end = .; end = .;
}
