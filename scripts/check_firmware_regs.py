#!/usr/bin/env python3
"""Cross-check firmware/src/stm32f4_regs.h against ST's CMSIS device header.

Usage: scripts/check_firmware_regs.py PATH/TO/stm32f405xx.h
(the header is in https://github.com/STMicroelectronics/cmsis_device_f4, Include/).

Checks every base address, bit position and register offset the firmware defines that the
CMSIS header defines too, by value: base addresses through the header's #define chains,
bits through its ``*_Pos``/``*_Msk`` macros, register offsets by the order of the fields in
its ``*_TypeDef`` structs. Prints one line per check and exits 1 on any mismatch.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

OURS = Path(__file__).resolve().parent.parent / "firmware" / "src" / "stm32f4_regs.h"

# our name -> the CMSIS expression it must equal
BITS = {
    "RCC_CR_HSEON": "RCC_CR_HSEON",
    "RCC_CR_HSERDY": "RCC_CR_HSERDY",
    "RCC_CR_PLLON": "RCC_CR_PLLON",
    "RCC_CR_PLLRDY": "RCC_CR_PLLRDY",
    "RCC_PLLCFGR_PLLM_Pos": "RCC_PLLCFGR_PLLM_Pos",
    "RCC_PLLCFGR_PLLN_Pos": "RCC_PLLCFGR_PLLN_Pos",
    "RCC_PLLCFGR_PLLP_Pos": "RCC_PLLCFGR_PLLP_Pos",
    "RCC_PLLCFGR_PLLSRC_HSE": "RCC_PLLCFGR_PLLSRC_HSE",
    "RCC_PLLCFGR_PLLQ_Pos": "RCC_PLLCFGR_PLLQ_Pos",
    "RCC_CFGR_SW_PLL": "RCC_CFGR_SW_PLL",
    "RCC_CFGR_SWS_Msk": "RCC_CFGR_SWS_Msk",
    "RCC_CFGR_SWS_PLL": "RCC_CFGR_SWS_PLL",
    "RCC_CFGR_HPRE_DIV1": "RCC_CFGR_HPRE_DIV1",
    "RCC_CFGR_PPRE1_DIV4": "RCC_CFGR_PPRE1_DIV4",
    "RCC_CFGR_PPRE2_DIV2": "RCC_CFGR_PPRE2_DIV2",
    "RCC_AHB1ENR_GPIOAEN": "RCC_AHB1ENR_GPIOAEN",
    "RCC_AHB1ENR_GPIOBEN": "RCC_AHB1ENR_GPIOBEN",
    "RCC_AHB1ENR_GPIOCEN": "RCC_AHB1ENR_GPIOCEN",
    "RCC_AHB1ENR_GPIODEN": "RCC_AHB1ENR_GPIODEN",
    "RCC_AHB1ENR_GPIOEEN": "RCC_AHB1ENR_GPIOEEN",
    "RCC_APB1ENR_TIM3EN": "RCC_APB1ENR_TIM3EN",
    "RCC_APB1ENR_TIM4EN": "RCC_APB1ENR_TIM4EN",
    "RCC_APB1ENR_USART2EN": "RCC_APB1ENR_USART2EN",
    "RCC_APB2ENR_TIM1EN": "RCC_APB2ENR_TIM1EN",
    "RCC_APB2ENR_USART1EN": "RCC_APB2ENR_USART1EN",
    "FLASH_ACR_LATENCY_5WS": "FLASH_ACR_LATENCY_5WS",
    "FLASH_ACR_PRFTEN": "FLASH_ACR_PRFTEN",
    "FLASH_ACR_ICEN": "FLASH_ACR_ICEN",
    "FLASH_ACR_DCEN": "FLASH_ACR_DCEN",
    "USART_SR_ORE": "USART_SR_ORE",
    "USART_SR_RXNE": "USART_SR_RXNE",
    "USART_SR_TC": "USART_SR_TC",
    "USART_SR_TXE": "USART_SR_TXE",
    "USART_CR1_RE": "USART_CR1_RE",
    "USART_CR1_TE": "USART_CR1_TE",
    "USART_CR1_RXNEIE": "USART_CR1_RXNEIE",
    "USART_CR1_TXEIE": "USART_CR1_TXEIE",
    "USART_CR1_UE": "USART_CR1_UE",
    "USART_BRR_DIV_Fraction_Pos": "USART_BRR_DIV_Fraction_Pos",
    "USART_BRR_DIV_Mantissa_Pos": "USART_BRR_DIV_Mantissa_Pos",
    "TIM_CR1_CEN": "TIM_CR1_CEN",
    "TIM_CR1_ARPE": "TIM_CR1_ARPE",
    "TIM_EGR_UG": "TIM_EGR_UG",
    "TIM_SMCR_SMS_ENCODER3": "(TIM_SMCR_SMS_0 | TIM_SMCR_SMS_1)",
    "TIM_CCMR1_CC1S_TI1": "TIM_CCMR1_CC1S_0",
    "TIM_CCMR1_CC2S_TI2": "TIM_CCMR1_CC2S_0",
    "TIM_CCMR1_IC1F_Pos": "TIM_CCMR1_IC1F_Pos",
    "TIM_CCMR1_IC2F_Pos": "TIM_CCMR1_IC2F_Pos",
    "TIM_CCMR1_OC1M_PWM1": "(TIM_CCMR1_OC1M_1 | TIM_CCMR1_OC1M_2)",
    "TIM_CCMR1_OC1PE": "TIM_CCMR1_OC1PE",
    "TIM_CCMR1_OC2M_PWM1": "(TIM_CCMR1_OC2M_1 | TIM_CCMR1_OC2M_2)",
    "TIM_CCMR1_OC2PE": "TIM_CCMR1_OC2PE",
    "TIM_CCER_CC1E": "TIM_CCER_CC1E",
    "TIM_CCER_CC2E": "TIM_CCER_CC2E",
    "TIM_BDTR_MOE": "TIM_BDTR_MOE",
    "USART1_IRQn": "USART1_IRQn",
    "USART2_IRQn": "USART2_IRQn",
}
BASES = [
    "PERIPH_BASE", "APB1PERIPH_BASE", "APB2PERIPH_BASE", "AHB1PERIPH_BASE", "TIM2_BASE",
    "TIM3_BASE", "TIM4_BASE", "USART2_BASE", "TIM1_BASE", "USART1_BASE", "GPIOA_BASE",
    "GPIOB_BASE", "GPIOC_BASE", "GPIOD_BASE", "GPIOE_BASE", "RCC_BASE", "FLASH_R_BASE",
]  # fmt: skip
# our struct -> (CMSIS struct, its fields checked by offset)
STRUCTS = {
    "rcc_t": "RCC_TypeDef",
    "gpio_t": "GPIO_TypeDef",
    "usart_t": "USART_TypeDef",
    "tim_t": "TIM_TypeDef",
}


def defines(text: str) -> dict[str, str]:
    out = {}
    for m in re.finditer(r"^\s*#define\s+(\w+)\s+(.+?)\s*(?:/\*.*)?$", text, re.M):
        out[m.group(1)] = m.group(2).strip()
    return out


def evaluate(expr: str, env: dict[str, str], depth: int = 0) -> int:
    if depth > 20:
        raise ValueError(expr)
    expr = re.sub(r"\b(0x[0-9A-Fa-f]+|\d+)[uUlL]*\b", r"\1", expr)
    expr = re.sub(r"\(\s*uint32_t\s*\)", "", expr)

    def sub(m: re.Match) -> str:
        name = m.group(0)
        if name in env:
            return f"({evaluate(env[name], env, depth + 1)})"
        raise KeyError(name)

    return int(eval(re.sub(r"\b[A-Za-z_]\w*\b", sub, expr), {}))  # constants only


def enum_values(text: str) -> dict[str, str]:
    return {m.group(1): m.group(2) for m in re.finditer(r"\b(\w+_IRQn)\s*=\s*(-?\d+)", text)}


def struct_offsets(text: str, name: str) -> dict[str, int]:
    """Field offsets of ``typedef struct { ... } name;`` (32-bit fields and arrays only)."""
    end = re.search(r"\}\s*" + name + r"\s*;", text)
    assert end, name
    body = text[text.rfind("typedef struct", 0, end.start()) : end.start()]
    off, out = 0, {}
    for line in body.splitlines():
        f = re.match(
            r"\s*(?:__IO|volatile)?\s*(?:const\s+)?uint32_t\s+(\w+)(?:\[(\d+)\])?\s*;", line
        )
        if not f:
            continue
        n = int(f.group(2) or 1)
        out[f.group(1)] = off
        off += 4 * n
    return out


def main(argv: list[str]) -> int:
    if len(argv) != 2:
        print(__doc__.strip().splitlines()[2], file=sys.stderr)
        return 2
    theirs_text = Path(argv[1]).read_text(errors="replace")
    ours_text = OURS.read_text()
    theirs = defines(theirs_text) | enum_values(theirs_text)
    ours = defines(ours_text)
    bad = 0
    checks = [(n, n) for n in BASES] + list(BITS.items())
    for our_name, their_expr in checks:
        a = evaluate(ours[our_name], ours)
        b = evaluate(their_expr, theirs)
        ok = a == b
        bad += not ok
        print(f"{'ok ' if ok else 'BAD'} {our_name:28s} 0x{a:08X}  CMSIS {their_expr} 0x{b:08X}")
    for ours_struct, their_struct in STRUCTS.items():
        mine = struct_offsets(ours_text, ours_struct)
        cmsis = struct_offsets(theirs_text, their_struct)
        for field, off in mine.items():
            if field.startswith("reserved"):
                continue
            ok = cmsis.get(field) == off
            bad += not ok
            print(f"{'ok ' if ok else 'BAD'} {ours_struct}.{field:20s} +0x{off:02X}  CMSIS "
                  f"{their_struct}.{field} +0x{cmsis.get(field, -1):02X}")  # fmt: skip
    n_fields = sum(len(struct_offsets(ours_text, s)) for s in STRUCTS)
    print(f"{len(checks)} constants and {n_fields} register offsets checked, {bad} mismatches")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
