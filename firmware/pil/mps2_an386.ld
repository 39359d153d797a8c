/* mps2_an386.ld - memory of QEMU's mps2-an386 (ARM MPS2 with the AN386 FPGA image, a
 * Cortex-M4F): 4 MiB of code SRAM at 0, 4 MiB of data SRAM at 0x20000000. Processor in the
 * loop only (docs/firmware.md); a robot's port has its own linker command file. */
MEMORY
{
  CODE (rx)  : ORIGIN = 0x00000000, LENGTH = 4M
  DATA (rwx) : ORIGIN = 0x20000000, LENGTH = 4M
}
ENTRY(pil_reset)
SECTIONS
{
  .text : {
    KEEP(*(.vectors))
    *(.text*)
    *(.rodata*)
    . = ALIGN(4);
  } > CODE
  .ARM.exidx : { *(.ARM.exidx*) } > CODE
  __data_load = LOADADDR(.data);
  .data : { __data_start = .; *(.data*); . = ALIGN(4); __data_end = .; } > DATA AT > CODE
  .bss (NOLOAD) : { __bss_start = .; *(.bss*) *(COMMON); . = ALIGN(4); __bss_end = .; } > DATA
  __stack_top = ORIGIN(DATA) + LENGTH(DATA);
}
