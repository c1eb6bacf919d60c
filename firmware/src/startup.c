/*
 * Reset handler and vector table for the STM32F405/F407 (RM0090 section 12.2, table 61:
 * 16 Cortex-M4 exceptions, then 82 interrupts). The reset handler copies .data from flash,
 * zeroes .bss, enables the FPU (CP10/CP11 full access, ARMv7-M ARM B3.2.20) and calls main.
 */
#include <stdint.h>

#include "stm32f4_regs.h"

extern uint32_t _sidata, _sdata, _edata, _sbss, _ebss, _estack;
extern int main(void);

void Reset_Handler(void);
void Default_Handler(void);
void SysTick_Handler(void) __attribute__((weak, alias("Default_Handler")));
void USART1_IRQHandler(void) __attribute__((weak, alias("Default_Handler")));
void USART2_IRQHandler(void) __attribute__((weak, alias("Default_Handler")));

#define N_VECTORS (16u + 82u)

__attribute__((section(".isr_vector"), used)) static void (*const vectors[N_VECTORS])(void) = {
    [0] = (void (*)(void))(uintptr_t)&_estack,
    [1] = Reset_Handler,
    [2] = Default_Handler,  /* NMI */
    [3] = Default_Handler,  /* HardFault */
    [4] = Default_Handler,  /* MemManage */
    [5] = Default_Handler,  /* BusFault */
    [6] = Default_Handler,  /* UsageFault */
    [11] = Default_Handler, /* SVCall */
    [12] = Default_Handler, /* DebugMon */
    [14] = Default_Handler, /* PendSV */
    [15] = SysTick_Handler,
    [16 + USART1_IRQn] = USART1_IRQHandler,
    [16 + USART2_IRQn] = USART2_IRQHandler,
};

void Reset_Handler(void)
{
    uint32_t *src = &_sidata;
    for (uint32_t *dst = &_sdata; dst < &_edata;) {
        *dst++ = *src++;
    }
    for (uint32_t *dst = &_sbss; dst < &_ebss;) {
        *dst++ = 0u;
    }
    SCB_CPACR |= 0xFu << 20; /* CP10, CP11: the FPU, before any float instruction */
    __asm volatile("dsb\n\tisb" ::: "memory");
    main();
    for (;;) {
    }
}

/* An unexpected exception: stop driving. A system reset brings the board back with the
 * RESET bit set, which the host sees (docs/protocol.md, "Reset report"). */
void Default_Handler(void)
{
    SCB_AIRCR = SCB_AIRCR_VECTKEY | SCB_AIRCR_SYSRESETREQ;
    for (;;) {
    }
}
