/* The golden test on QEMU's mps2-an386: code and constants in ZBT SSRAM1 at 0 (the vector table
 * first), data and stack in ZBT SSRAM2/3, as firmware/memory.x. */
MEMORY
{
  FLASH (rx)  : ORIGIN = 0x00000000, LENGTH = 4M
  RAM   (rwx) : ORIGIN = 0x20000000, LENGTH = 4M
}

ENTRY(Reset_Handler)

SECTIONS
{
  .vectors : { KEEP(*(.vectors)) } > FLASH
  .text : { *(.text*) *(.rodata*) } > FLASH
  .ARM.exidx : { *(.ARM.exidx*) } > FLASH
  .data : { *(.data*) } > RAM
  .bss (NOLOAD) : ALIGN(4)
  {
    __bss_start__ = .;
    *(.bss*) *(COMMON)
    . = ALIGN(4);
    __bss_end__ = .;
  } > RAM
  /* newlib's sbrk grows the heap from `end` towards the stack. */
  end = .;
  __stack_top = ORIGIN(RAM) + LENGTH(RAM);
}
