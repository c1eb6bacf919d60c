/*
 * The few STM32F405/F407 and Cortex-M4 registers this firmware touches, named as RM0090
 * (STM32F4 reference manual, rev. 19) and the ARMv7-M ARM name them. Only what is used is
 * here. Addresses and bit positions are cross-checked against ST's CMSIS device header
 * (STMicroelectronics/cmsis_device_f4, Include/stm32f405xx.h) by
 * scripts/check_firmware_regs.py; docs/firmware.md records the result.
 */
#ifndef STM32F4_REGS_H
#define STM32F4_REGS_H

#include <stdint.h>

#define REG32(addr) (*(volatile uint32_t *)(uintptr_t)(addr))

/* ---- memory map, RM0090 section 2.3 (table 1) ---- */
#define PERIPH_BASE 0x40000000u
#define APB1PERIPH_BASE PERIPH_BASE
#define APB2PERIPH_BASE (PERIPH_BASE + 0x00010000u)
#define AHB1PERIPH_BASE (PERIPH_BASE + 0x00020000u)

#define TIM2_BASE (APB1PERIPH_BASE + 0x0000u)
#define TIM3_BASE (APB1PERIPH_BASE + 0x0400u)
#define TIM4_BASE (APB1PERIPH_BASE + 0x0800u)
#define USART2_BASE (APB1PERIPH_BASE + 0x4400u)
#define TIM1_BASE (APB2PERIPH_BASE + 0x0000u)
#define USART1_BASE (APB2PERIPH_BASE + 0x1000u)
#define GPIOA_BASE (AHB1PERIPH_BASE + 0x0000u)
#define GPIOB_BASE (AHB1PERIPH_BASE + 0x0400u)
#define GPIOC_BASE (AHB1PERIPH_BASE + 0x0800u)
#define GPIOD_BASE (AHB1PERIPH_BASE + 0x0C00u)
#define GPIOE_BASE (AHB1PERIPH_BASE + 0x1000u)
#define RCC_BASE (AHB1PERIPH_BASE + 0x3800u)
#define FLASH_R_BASE (AHB1PERIPH_BASE + 0x3C00u)

/* ---- RCC, RM0090 section 7.3 ---- */
typedef struct {
    volatile uint32_t CR;         /* 0x00 clock control, 7.3.1 */
    volatile uint32_t PLLCFGR;    /* 0x04 PLL configuration, 7.3.2 */
    volatile uint32_t CFGR;       /* 0x08 clock configuration, 7.3.3 */
    volatile uint32_t CIR;        /* 0x0C */
    volatile uint32_t AHB1RSTR;   /* 0x10 */
    volatile uint32_t AHB2RSTR;   /* 0x14 */
    volatile uint32_t AHB3RSTR;   /* 0x18 */
    uint32_t reserved0;           /* 0x1C */
    volatile uint32_t APB1RSTR;   /* 0x20 */
    volatile uint32_t APB2RSTR;   /* 0x24 */
    uint32_t reserved1[2];        /* 0x28 */
    volatile uint32_t AHB1ENR;    /* 0x30 AHB1 peripheral clock enable, 7.3.10 */
    volatile uint32_t AHB2ENR;    /* 0x34 */
    volatile uint32_t AHB3ENR;    /* 0x38 */
    uint32_t reserved2;           /* 0x3C */
    volatile uint32_t APB1ENR;    /* 0x40 APB1 peripheral clock enable, 7.3.13 */
    volatile uint32_t APB2ENR;    /* 0x44 APB2 peripheral clock enable, 7.3.14 */
} rcc_t;
#define RCC ((rcc_t *)RCC_BASE)

#define RCC_CR_HSEON (1u << 16)
#define RCC_CR_HSERDY (1u << 17)
#define RCC_CR_PLLON (1u << 24)
#define RCC_CR_PLLRDY (1u << 25)
#define RCC_PLLCFGR_PLLM_Pos 0u
#define RCC_PLLCFGR_PLLN_Pos 6u
#define RCC_PLLCFGR_PLLP_Pos 16u
#define RCC_PLLCFGR_PLLSRC_HSE (1u << 22)
#define RCC_PLLCFGR_PLLQ_Pos 24u
#define RCC_CFGR_SW_PLL 0x2u
#define RCC_CFGR_SWS_Msk (0x3u << 2)
#define RCC_CFGR_SWS_PLL (0x2u << 2)
#define RCC_CFGR_HPRE_DIV1 (0x0u << 4)
#define RCC_CFGR_PPRE1_DIV4 (0x5u << 10)
#define RCC_CFGR_PPRE2_DIV2 (0x4u << 13)
#define RCC_AHB1ENR_GPIOAEN (1u << 0)
#define RCC_AHB1ENR_GPIOBEN (1u << 1)
#define RCC_AHB1ENR_GPIOCEN (1u << 2)
#define RCC_AHB1ENR_GPIODEN (1u << 3)
#define RCC_AHB1ENR_GPIOEEN (1u << 4)
#define RCC_APB1ENR_TIM3EN (1u << 1)
#define RCC_APB1ENR_TIM4EN (1u << 2)
#define RCC_APB1ENR_USART2EN (1u << 17)
#define RCC_APB2ENR_TIM1EN (1u << 0)
#define RCC_APB2ENR_USART1EN (1u << 4)

/* ---- FLASH interface, RM0090 section 3.9.1 ---- */
#define FLASH_ACR REG32(FLASH_R_BASE + 0x00u)
#define FLASH_ACR_LATENCY_5WS 0x5u
#define FLASH_ACR_PRFTEN (1u << 8)
#define FLASH_ACR_ICEN (1u << 9)
#define FLASH_ACR_DCEN (1u << 10)

/* ---- GPIO, RM0090 section 8.4 ---- */
typedef struct {
    volatile uint32_t MODER;   /* 0x00 mode, 8.4.1: 00 in, 01 out, 10 alternate, 11 analog */
    volatile uint32_t OTYPER;  /* 0x04 */
    volatile uint32_t OSPEEDR; /* 0x08 */
    volatile uint32_t PUPDR;   /* 0x0C pull-up/down, 8.4.4: 01 up */
    volatile uint32_t IDR;     /* 0x10 */
    volatile uint32_t ODR;     /* 0x14 */
    volatile uint32_t BSRR;    /* 0x18 bit set (0..15) / reset (16..31), 8.4.7 */
    volatile uint32_t LCKR;    /* 0x1C */
    volatile uint32_t AFR[2];  /* 0x20 AFRL, 0x24 AFRH, 8.4.9-10: 4 bits a pin */
} gpio_t;
#define GPIOA ((gpio_t *)GPIOA_BASE)
#define GPIOB ((gpio_t *)GPIOB_BASE)
#define GPIOC ((gpio_t *)GPIOC_BASE)
#define GPIOD ((gpio_t *)GPIOD_BASE)
#define GPIOE ((gpio_t *)GPIOE_BASE)

/* ---- USART, RM0090 section 30.6 ---- */
typedef struct {
    volatile uint32_t SR;   /* 0x00 status, 30.6.1 */
    volatile uint32_t DR;   /* 0x04 data, 30.6.2 */
    volatile uint32_t BRR;  /* 0x08 baud rate, 30.6.3 */
    volatile uint32_t CR1;  /* 0x0C control 1, 30.6.4 */
    volatile uint32_t CR2;  /* 0x10 */
    volatile uint32_t CR3;  /* 0x14 */
    volatile uint32_t GTPR; /* 0x18 */
} usart_t;
#define USART1 ((usart_t *)USART1_BASE)
#define USART2 ((usart_t *)USART2_BASE)

#define USART_SR_ORE (1u << 3)
#define USART_SR_RXNE (1u << 5)
#define USART_SR_TC (1u << 6)
#define USART_SR_TXE (1u << 7)
#define USART_CR1_RE (1u << 2)
#define USART_CR1_TE (1u << 3)
#define USART_CR1_RXNEIE (1u << 5)
#define USART_CR1_TXEIE (1u << 7)
#define USART_CR1_UE (1u << 13)
#define USART_BRR_DIV_Fraction_Pos 0u
#define USART_BRR_DIV_Mantissa_Pos 4u

/* ---- general-purpose and advanced timers, RM0090 sections 17.4 (TIM1) and 18.4 (TIM2-5) ---- */
typedef struct {
    volatile uint32_t CR1;   /* 0x00 */
    volatile uint32_t CR2;   /* 0x04 */
    volatile uint32_t SMCR;  /* 0x08 slave mode: SMS = 011 encoder mode 3, 18.4.3 */
    volatile uint32_t DIER;  /* 0x0C */
    volatile uint32_t SR;    /* 0x10 */
    volatile uint32_t EGR;   /* 0x14 */
    volatile uint32_t CCMR1; /* 0x18 */
    volatile uint32_t CCMR2; /* 0x1C */
    volatile uint32_t CCER;  /* 0x20 */
    volatile uint32_t CNT;   /* 0x24 */
    volatile uint32_t PSC;   /* 0x28 */
    volatile uint32_t ARR;   /* 0x2C */
    volatile uint32_t RCR;   /* 0x30 */
    volatile uint32_t CCR1;  /* 0x34 */
    volatile uint32_t CCR2;  /* 0x38 */
    volatile uint32_t CCR3;  /* 0x3C */
    volatile uint32_t CCR4;  /* 0x40 */
    volatile uint32_t BDTR;  /* 0x44 break and dead-time (TIM1/8 only), 17.4.18 */
} tim_t;
#define TIM1 ((tim_t *)TIM1_BASE)
#define TIM3 ((tim_t *)TIM3_BASE)
#define TIM4 ((tim_t *)TIM4_BASE)

#define TIM_CR1_CEN (1u << 0)
#define TIM_CR1_ARPE (1u << 7)
#define TIM_EGR_UG (1u << 0)
#define TIM_SMCR_SMS_ENCODER3 0x3u            /* counts on both TI1 and TI2 edges */
#define TIM_CCMR1_CC1S_TI1 (0x1u << 0)        /* CC1 is an input, IC1 on TI1 */
#define TIM_CCMR1_CC2S_TI2 (0x1u << 8)        /* CC2 is an input, IC2 on TI2 */
#define TIM_CCMR1_IC1F_Pos 4u
#define TIM_CCMR1_IC2F_Pos 12u
#define TIM_CCMR1_OC1M_PWM1 (0x6u << 4)
#define TIM_CCMR1_OC1PE (1u << 3)
#define TIM_CCMR1_OC2M_PWM1 (0x6u << 12)
#define TIM_CCMR1_OC2PE (1u << 11)
#define TIM_CCER_CC1E (1u << 0)
#define TIM_CCER_CC2E (1u << 4)
#define TIM_BDTR_MOE (1u << 15)

/* ---- Cortex-M4 system control space (ARMv7-M ARM B3.2, B3.3, B3.4) ---- */
#define SYST_CSR REG32(0xE000E010u) /* SysTick control and status */
#define SYST_RVR REG32(0xE000E014u) /* reload value */
#define SYST_CVR REG32(0xE000E018u) /* current value */
#define SYST_CSR_ENABLE (1u << 0)
#define SYST_CSR_TICKINT (1u << 1)
#define SYST_CSR_CLKSOURCE (1u << 2) /* 1: the processor clock */
#define NVIC_ISER(n) REG32(0xE000E100u + 4u * (n))
#define NVIC_IPR_BYTE(irq) (*(volatile uint8_t *)(uintptr_t)(0xE000E400u + (irq)))
#define SCB_CPACR REG32(0xE000ED88u) /* coprocessor access: CP10/CP11 full = the FPU */
#define SCB_AIRCR REG32(0xE000ED0Cu)
#define SCB_AIRCR_VECTKEY (0x05FAu << 16)
#define SCB_AIRCR_SYSRESETREQ (1u << 2)

#define USART1_IRQn 37u
#define USART2_IRQn 38u

static inline void nvic_enable(uint32_t irq, uint8_t priority)
{
    NVIC_IPR_BYTE(irq) = (uint8_t)(priority << 4); /* 4 priority bits on the STM32F4 */
    NVIC_ISER(irq / 32u) = 1u << (irq % 32u);
}

#endif /* STM32F4_REGS_H */
