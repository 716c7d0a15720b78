/* mc_bsp_boot.ld -- the boot stage: at address 0 (the reset vector), 32 KiB (mc_bsp.h: the memory map) */
MEMORY
{
    CODE (rx)  : ORIGIN = 0x00000000, LENGTH = 0x8000
    RAM (rwx)  : ORIGIN = 0x20000000, LENGTH = 0x003FF000
    KEEP (rw)  : ORIGIN = 0x203FF000, LENGTH = 0x00001000
}
ENTRY(mc_bsp_reset_handler)
SECTIONS
{
    .text : {
        KEEP(*(.vectors))
        *(.text .text.*)
        *(.rodata .rodata.*)
        . = ALIGN(4);
    } > CODE
    .ARM.exidx : { *(.ARM.exidx*) } > CODE
    .data : {
        __data_start = .;
        *(.data .data.*)
        . = ALIGN(4);
        __data_end = .;
    } > RAM AT > CODE
    __data_load = LOADADDR(.data);
    .bss (NOLOAD) : {
        __bss_start = .;
        *(.bss .bss.* COMMON)
        . = ALIGN(4);
        __bss_end = .;
    } > RAM
    .noinit (NOLOAD) : { *(.noinit) } > KEEP
    __stack_top = ORIGIN(RAM) + LENGTH(RAM);
}
