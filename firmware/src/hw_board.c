/*
 * hw=board: an STM32F405/F407 board (STM32F4-Discovery class) driving two H-bridges.
 *   clock   8 MHz HSE → PLL 168 MHz (RM0090 6.3.2/7.3.2: M 8, N 336, P 2, Q 7); APB1 42 MHz,
 *           APB2 84 MHz; flash 5 wait states (RM0090 3.5.1, table 10). Each wait has a
 *           timeout: without the crystal the board runs on the 16 MHz HSI.
 *   link    USART1, TX PB6 / RX PB7 (AF7), 921 600 baud 8N1 (BRR = f_PCLK2 / baud with
 *           OVER8 = 0, RM0090 30.3.4: 84 MHz / 921 600 = 91.1 → 91, +0.16 %). RX and TX by
 *           interrupt through ring buffers.
 *   PWM     TIM1 CH1 PE9 (right), CH2 PE11 (left) (AF1), 20 kHz edge-aligned PWM mode 1
 *           (RM0090 17.3.10); direction PE7 (right), PE8 (left); driver enable PE10.
 *   encoder TIM3 CH1/CH2 PB4/PB5 (right), TIM4 CH1/CH2 PD12/PD13 (left) (AF2), encoder
 *           mode 3 (RM0090 18.3.12), input filter f_CK_INT/N=8.
 * Torque → duty through motor_model.c with the constants of board_config.h.
 * None of this runs in QEMU (its RCC, timers and GPIO are stubs); docs/firmware.md lists
 * what remains to be checked on a real board.
 */
#include "../wmr_link.h"
#include "board_config.h"
#include "hw_common.h"
#include "motor_model.h"
#include "stm32f4_regs.h"

#define HSI_HZ 16000000u
#define CLOCK_TIMEOUT_LOOPS 100000u /* > 2 ms at 16 MHz; the HSE starts in < 2 ms */
#define TX_RING_SIZE 512u
#define TWO_PI 6.28318531f

static uint32_t core_hz = HSI_HZ, pclk2_hz = HSI_HZ, tim1_hz = HSI_HZ;
static const motor_model_t motor = {
    MOTOR_TORQUE_CONSTANT_NM_PER_A, MOTOR_BACK_EMF_V_PER_RADPS, MOTOR_RESISTANCE_OHM,
    MOTOR_SUPPLY_V, MOTOR_CURRENT_MODE != 0};

/* TX ring: the main loop writes tx_ring[head] and advances tx_head; the TXE interrupt reads
 * tx_ring[tail] and advances tx_tail. One writer per index, as for RX (hw_common.c). */
static volatile uint8_t tx_ring[TX_RING_SIZE];
static volatile uint32_t tx_head, tx_tail;

static int16_t enc_last[2];
static int32_t enc_window[2][SPEED_WINDOW_TICKS];
static int32_t enc_sum[2];
static uint32_t enc_i;
static float speed_radps[2];

static bool wait_set(volatile uint32_t *reg, uint32_t mask, uint32_t want)
{
    for (uint32_t k = 0; k < CLOCK_TIMEOUT_LOOPS; k++) {
        if ((*reg & mask) == want) {
            return true;
        }
    }
    return false;
}

static void clock_init(void)
{
    FLASH_ACR = FLASH_ACR_LATENCY_5WS | FLASH_ACR_PRFTEN | FLASH_ACR_ICEN | FLASH_ACR_DCEN;
    RCC->CR |= RCC_CR_HSEON;
    if (!wait_set(&RCC->CR, RCC_CR_HSERDY, RCC_CR_HSERDY)) {
        return; /* no crystal: stay on HSI */
    }
    RCC->PLLCFGR = (8u << RCC_PLLCFGR_PLLM_Pos) | (336u << RCC_PLLCFGR_PLLN_Pos) |
                   (0u << RCC_PLLCFGR_PLLP_Pos) /* P = 2 */ | RCC_PLLCFGR_PLLSRC_HSE |
                   (7u << RCC_PLLCFGR_PLLQ_Pos);
    RCC->CR |= RCC_CR_PLLON;
    if (!wait_set(&RCC->CR, RCC_CR_PLLRDY, RCC_CR_PLLRDY)) {
        return;
    }
    /* bus prescalers first, so APB1 never runs above its 42 MHz, then the switch */
    RCC->CFGR = RCC_CFGR_HPRE_DIV1 | RCC_CFGR_PPRE1_DIV4 | RCC_CFGR_PPRE2_DIV2;
    RCC->CFGR |= RCC_CFGR_SW_PLL;
    if (!wait_set(&RCC->CFGR, RCC_CFGR_SWS_Msk, RCC_CFGR_SWS_PLL)) {
        return;
    }
    core_hz = 168000000u;
    pclk2_hz = 84000000u;
    tim1_hz = 168000000u; /* APB2 prescaler ≠ 1: timer clock = 2 × PCLK2 (RM0090 7.2) */
}

static void pin_af(gpio_t *g, uint32_t pin, uint32_t af)
{
    g->MODER = (g->MODER & ~(3u << (2u * pin))) | (2u << (2u * pin));
    g->OSPEEDR |= 2u << (2u * pin);
    g->AFR[pin / 8u] = (g->AFR[pin / 8u] & ~(0xFu << (4u * (pin % 8u)))) |
                       (af << (4u * (pin % 8u)));
}

static void pin_out(gpio_t *g, uint32_t pin)
{
    g->BSRR = 1u << (pin + 16u); /* low before it becomes an output */
    g->MODER = (g->MODER & ~(3u << (2u * pin))) | (1u << (2u * pin));
}

static void pin_write(gpio_t *g, uint32_t pin, bool high)
{
    g->BSRR = high ? (1u << pin) : (1u << (pin + 16u));
}

static void encoder_init(tim_t *t)
{
    t->SMCR = TIM_SMCR_SMS_ENCODER3;
    t->CCMR1 = TIM_CCMR1_CC1S_TI1 | TIM_CCMR1_CC2S_TI2 | (3u << TIM_CCMR1_IC1F_Pos) |
               (3u << TIM_CCMR1_IC2F_Pos);
    t->CCER = 0u; /* both inputs non-inverted */
    t->ARR = 0xFFFFu;
    t->CNT = 0u;
    t->CR1 = TIM_CR1_CEN;
}

void hw_init(void)
{
    clock_init();
    RCC->AHB1ENR |= RCC_AHB1ENR_GPIOBEN | RCC_AHB1ENR_GPIODEN | RCC_AHB1ENR_GPIOEEN;
    RCC->APB1ENR |= RCC_APB1ENR_TIM3EN | RCC_APB1ENR_TIM4EN;
    RCC->APB2ENR |= RCC_APB2ENR_TIM1EN | RCC_APB2ENR_USART1EN;

    /* link */
    pin_af(GPIOB, 6u, 7u);
    pin_af(GPIOB, 7u, 7u);
    GPIOB->PUPDR = (GPIOB->PUPDR & ~(3u << 14)) | (1u << 14); /* RX idles high */
    USART1->BRR = (pclk2_hz + BOARD_LINK_BAUD / 2u) / BOARD_LINK_BAUD;
    USART1->CR1 = USART_CR1_UE | USART_CR1_TE | USART_CR1_RE | USART_CR1_RXNEIE;
    nvic_enable(USART1_IRQn, 1u);

    /* PWM, direction and enable: all low (no torque) before the timer starts */
    pin_out(GPIOE, 7u);
    pin_out(GPIOE, 8u);
    pin_out(GPIOE, 10u);
    pin_af(GPIOE, 9u, 1u);
    pin_af(GPIOE, 11u, 1u);
    TIM1->PSC = 0u;
    TIM1->ARR = tim1_hz / BOARD_PWM_HZ - 1u;
    TIM1->CCR1 = 0u;
    TIM1->CCR2 = 0u;
    TIM1->CCMR1 = TIM_CCMR1_OC1M_PWM1 | TIM_CCMR1_OC1PE | TIM_CCMR1_OC2M_PWM1 | TIM_CCMR1_OC2PE;
    TIM1->CCER = TIM_CCER_CC1E | TIM_CCER_CC2E;
    TIM1->BDTR = TIM_BDTR_MOE; /* the advanced timer's outputs need the main enable */
    TIM1->EGR = TIM_EGR_UG;
    TIM1->CR1 = TIM_CR1_ARPE | TIM_CR1_CEN;
    pin_write(GPIOE, 10u, true);

    /* encoders */
    pin_af(GPIOB, 4u, 2u);
    pin_af(GPIOB, 5u, 2u);
    pin_af(GPIOD, 12u, 2u);
    pin_af(GPIOD, 13u, 2u);
    encoder_init(TIM3);
    encoder_init(TIM4);

    hw_systick_start(core_hz);
}

void USART1_IRQHandler(void)
{
    uint32_t sr = USART1->SR;
    if (sr & (USART_SR_RXNE | USART_SR_ORE)) {
        hw_rx_push((uint8_t)USART1->DR); /* reading DR also clears an overrun */
    }
    if ((USART1->CR1 & USART_CR1_TXEIE) && (sr & USART_SR_TXE)) {
        uint32_t tail = tx_tail;
        if (tail == tx_head) {
            USART1->CR1 &= ~USART_CR1_TXEIE;
        } else {
            USART1->DR = tx_ring[tail % TX_RING_SIZE];
            tx_tail = tail + 1u;
        }
    }
}

size_t hw_link_write(const uint8_t *data, size_t len)
{
    size_t n = 0;
    uint32_t head = tx_head;
    while (n < len && head - tx_tail < TX_RING_SIZE) {
        tx_ring[head % TX_RING_SIZE] = data[n++];
        head++;
    }
    tx_head = head;
    USART1->CR1 |= USART_CR1_TXEIE;
    return n; /* a frame that does not fit is cut; the host's CRC drops it */
}

static void set_motor(volatile uint32_t *ccr, uint32_t dir_pin, float duty)
{
    float mag = duty < 0.0f ? -duty : duty;
    pin_write(GPIOE, dir_pin, duty < 0.0f);
    *ccr = (uint32_t)(mag * (float)(TIM1->ARR + 1u));
}

void hw_set_torque(float right_nm, float left_nm)
{
    float dr = motor_duty_from_torque(&motor, right_nm, speed_radps[0]);
    float dl = motor_duty_from_torque(&motor, left_nm, speed_radps[1]);
    set_motor(&TIM1->CCR1, 7u, (float)MOTOR_SIGN_RIGHT * dr);
    set_motor(&TIM1->CCR2, 8u, (float)MOTOR_SIGN_LEFT * dl);
}

void hw_step(uint32_t now_us)
{
    (void)now_us;
    int16_t cnt[2] = {(int16_t)TIM3->CNT, (int16_t)TIM4->CNT};
    const int32_t sign[2] = {ENCODER_SIGN_RIGHT, ENCODER_SIGN_LEFT};
    for (int k = 0; k < 2; k++) {
        int32_t delta = sign[k] * (int32_t)(int16_t)(cnt[k] - enc_last[k]);
        enc_last[k] = cnt[k];
        enc_sum[k] += delta - enc_window[k][enc_i];
        enc_window[k][enc_i] = delta;
        speed_radps[k] = (float)enc_sum[k] * TWO_PI /
                         ((float)ENCODER_COUNTS_PER_REV * (float)SPEED_WINDOW_TICKS *
                          (float)HW_TICK_US * 1e-6f);
    }
    enc_i = (enc_i + 1u) % SPEED_WINDOW_TICKS;
}

void hw_wheel_speeds(float *right_radps, float *left_radps)
{
    *right_radps = speed_radps[0];
    *left_radps = speed_radps[1];
}
