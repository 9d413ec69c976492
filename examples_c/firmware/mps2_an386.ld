/*
 * Linker script for QEMU's mps2-an386 (Arm MPS2 with the AN386 FPGA image:
 * Cortex-M4 with FPU). Memory map of the AN385/AN386 images as QEMU models it
 * (hw/arm/mps2.c):
 *   0x00000000 .. 0x003fffff  ZBT SSRAM1, 4 MiB: code and constants; QEMU
 *                             loads the ELF here and boots from its vector
 *                             table at 0 (we call it FLASH: read-only use).
 *   0x20000000 .. 0x203fffff  ZBT SSRAM2&3, 4 MiB: data, bss and stack.
 *   (0x01000000 16 KiB block RAM and 0x21000000 16 MiB PSRAM are unused.)
 *
 * The link fails when static data plus the reserved stack exceed
 * BF_RAM_BUDGET (64 KiB, the bar of issue 6), although the machine has more.
 *
 * Layout of RAM, lowest address first: the stack, then .data, then .bss. The
 * stack grows down towards 0x20000000, so an overflow runs off the bottom of
 * RAM instead of silently corrupting .data/.bss; the painted stack also
 * reports it (high-water mark == reserved size).
 */
BF_RAM_BUDGET = 64K;
/* 14 KiB: the deepest use, a demonstration update, measures 10.5-11.4 KiB. */
BF_STACK_SIZE = DEFINED(BF_STACK_SIZE) ? BF_STACK_SIZE : 14K;

MEMORY
{
  FLASH (rx)  : ORIGIN = 0x00000000, LENGTH = 4M
  RAM   (rwx) : ORIGIN = 0x20000000, LENGTH = 4M
}

ENTRY(Reset_Handler)

SECTIONS
{
  .vectors ORIGIN(FLASH) :
  {
    KEEP(*(.vectors))
  } > FLASH

  .text :
  {
    *(.text .text.*)
    *(.rodata .rodata.*)
    . = ALIGN(4);
  } > FLASH

  /* Unwind tables: the Rust library is built with panic = "abort" and the C
     code with -fno-exceptions, but keep them if some object carries them. */
  .ARM.extab : { *(.ARM.extab* .gnu.linkonce.armextab.*) } > FLASH
  .ARM.exidx : { *(.ARM.exidx* .gnu.linkonce.armexidx.*) } > FLASH

  .stack (NOLOAD) :
  {
    . = ALIGN(8);
    __stack_start = .;
    . += BF_STACK_SIZE;
    . = ALIGN(8);
    __stack_top = .;
  } > RAM

  .data : ALIGN(8)
  {
    __data_start = .;
    *(.data .data.*)
    . = ALIGN(8);
    __data_end = .;
  } > RAM AT > FLASH
  __data_load = LOADADDR(.data);

  .bss (NOLOAD) : ALIGN(8)
  {
    __bss_start = .;
    *(.bss .bss.*)
    *(COMMON)
    . = ALIGN(8);
    __bss_end = .;
  } > RAM

  __ram_end = .;
  ASSERT(__ram_end - ORIGIN(RAM) <= BF_RAM_BUDGET,
         "static RAM plus stack exceed the 64 KiB budget")
}
