/*
 * Startup for the Cortex-M4F of QEMU's mps2-an386: vector table, reset
 * handler, fault handlers, semihosting, and the stack high-water mark.
 *
 * Reset: enable the FPU (CPACR) before any floating-point instruction can
 * run, paint the stack with a known pattern, copy .data from flash, zero
 * .bss, call main(), and exit through semihosting with main's status.
 */
#include <stddef.h>
#include <stdint.h>

#include "platform.h"
#include "semihost.h"

/* Symbols of mps2_an386.ld. */
extern uint32_t __stack_start[], __stack_top[];
extern uint32_t __data_start[], __data_end[], __data_load[];
extern uint32_t __bss_start[], __bss_end[];

int main(void);

/* The pattern painted over the unused stack at reset. */
#define STACK_PAINT 0xC0FFEE5Au

/* ---- semihosting ---------------------------------------------------- */

#define SYS_WRITE0 0x04u
#define SYS_EXIT_EXTENDED 0x20u
#define ADP_STOPPED_APPLICATION_EXIT 0x20026u

static uint32_t semihost_call(uint32_t op, const void *arg)
{
    register uint32_t r0 __asm__("r0") = op;
    register const void *r1 __asm__("r1") = arg;
    __asm__ volatile("bkpt 0xAB" : "+r"(r0) : "r"(r1) : "memory");
    return r0;
}

void semihost_write0(const char *s)
{
    (void)semihost_call(SYS_WRITE0, s);
}

void semihost_exit(uint32_t status)
{
    const uint32_t block[2] = {ADP_STOPPED_APPLICATION_EXIT, status};
    (void)semihost_call(SYS_EXIT_EXTENDED, block);
    for (;;) {
        __asm__ volatile("wfi");
    }
}

/* ---- platform.h for the firmware ------------------------------------ */

void platform_write(const char *s)
{
    semihost_write0(s);
}

size_t platform_stack_reserved(void)
{
    return (size_t)((uintptr_t)__stack_top - (uintptr_t)__stack_start);
}

/* Deepest stack use since reset: the painted words still intact at the
 * bottom of the stack were never touched. */
size_t platform_stack_high_water(void)
{
    const uint32_t *p = __stack_start;
    while (p < __stack_top && *p == STACK_PAINT) {
        p++;
    }
    return (size_t)((uintptr_t)__stack_top - (uintptr_t)p);
}

/* ---- reset and faults ----------------------------------------------- */

/* The loops stay loops (not memcpy/memset calls): nothing is linked yet that
 * the startup code could rely on, and the smoke test links no library. */
__attribute__((noreturn, used, optimize("no-tree-loop-distribute-patterns")))
static void reset_c(void)
{
    /* Paint the stack below our own frame (keep a margin of 64 bytes). */
    uint32_t *sp;
    __asm__ volatile("mov %0, sp" : "=r"(sp));
    for (uint32_t *p = __stack_start; p < sp - 16; p++) {
        *p = STACK_PAINT;
    }
    for (uint32_t *src = __data_load, *dst = __data_start; dst < __data_end;) {
        *dst++ = *src++;
    }
    for (uint32_t *dst = __bss_start; dst < __bss_end;) {
        *dst++ = 0;
    }
    semihost_exit((uint32_t)main());
}

/* The first instructions after reset, in assembly so that the compiler
 * cannot place a floating-point instruction (or a stacked VFP register)
 * before the FPU is enabled: CPACR (0xE000ED88) bits 20..23 give full access
 * to CP10 and CP11; DSB and ISB make the new setting take effect. */
__attribute__((naked, noreturn)) void Reset_Handler(void)
{
    __asm__ volatile(
        "ldr r0, =0xE000ED88\n"
        "ldr r1, [r0]\n"
        "orr r1, r1, #(0xF << 20)\n"
        "str r1, [r0]\n"
        "dsb\n"
        "isb\n"
        "ldr r0, =__stack_top\n"
        "mov sp, r0\n"
        "b reset_c\n");
}

static void write_hex(uint32_t v)
{
    char buf[11] = "0x";
    for (int i = 0; i < 8; i++) {
        buf[2 + i] = "0123456789abcdef"[(v >> (28 - 4 * i)) & 0xFu];
    }
    buf[10] = '\0';
    semihost_write0(buf);
}

/* Every fault ends the run with status 3 and the fault status registers, so
 * that a crash under QEMU is a failed test, not a hang. */
__attribute__((noreturn)) static void fault(const char *what)
{
    volatile const uint32_t *scb = (volatile const uint32_t *)0xE000ED28u;
    semihost_write0("\nFAULT: ");
    semihost_write0(what);
    semihost_write0(" CFSR=");
    write_hex(scb[0]);
    semihost_write0(" HFSR=");
    write_hex(scb[1]);
    semihost_write0(" BFAR=");
    write_hex(scb[4]);
    semihost_write0("\n");
    semihost_exit(3);
}

void NMI_Handler(void) { fault("NMI"); }
void HardFault_Handler(void) { fault("HardFault"); }
void MemManage_Handler(void) { fault("MemManage"); }
void BusFault_Handler(void) { fault("BusFault"); }
void UsageFault_Handler(void) { fault("UsageFault"); }
void Default_Handler(void) { fault("unexpected exception"); }

typedef void (*vector_t)(void);

/* Cortex-M vector table: initial stack pointer, then the handlers. */
__attribute__((section(".vectors"), used)) static const vector_t vectors[16] = {
    [0] = (vector_t)(uintptr_t)__stack_top,
    [1] = Reset_Handler,
    [2] = NMI_Handler,
    [3] = HardFault_Handler,
    [4] = MemManage_Handler,
    [5] = BusFault_Handler,
    [6] = UsageFault_Handler,
    [11] = Default_Handler, /* SVCall */
    [12] = Default_Handler, /* DebugMon */
    [14] = Default_Handler, /* PendSV */
    [15] = Default_Handler, /* SysTick */
    /* No external interrupt is enabled, so the table ends here. */
};
