/*
 * Start-up of the golden test on QEMU's mps2-an386 (Cortex-M4F): the vector table, FPU on,
 * .bss cleared, newlib's semihosting (rdimon) handles opened, main, exit with its status.
 *
 * .data needs no copy: link.ld places it in RAM at its load address, and QEMU loads it there.
 */
#include <stdint.h>
#include <stdlib.h>

extern int main(void);
extern void initialise_monitor_handles(void);
extern uint32_t __bss_start__[], __bss_end__[], __stack_top[];

void Reset_Handler(void);
void Fault_Handler(void);

void Reset_Handler(void)
{
    /* The hard-float ABI uses the FPU, which is off after reset: full access to CP10 and CP11. */
    *(volatile uint32_t *)0xE000ED88u |= 0xFu << 20;
    __asm volatile("dsb\n\tisb" ::: "memory");
    for (uint32_t *p = __bss_start__; p < __bss_end__; p++)
        *p = 0;
    initialise_monitor_handles();
    exit(main());
}

/* A fault (a wild pointer, or a trap) ends the run with a status the test reports. */
void Fault_Handler(void)
{
    _Exit(3);
}

__attribute__((section(".vectors"), used)) static const uintptr_t vectors[16] = {
    (uintptr_t)__stack_top,
    (uintptr_t)Reset_Handler,
    (uintptr_t)Fault_Handler, /* NMI */
    (uintptr_t)Fault_Handler, /* HardFault */
    (uintptr_t)Fault_Handler, /* MemManage */
    (uintptr_t)Fault_Handler, /* BusFault */
    (uintptr_t)Fault_Handler, /* UsageFault */
};
