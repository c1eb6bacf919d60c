/*
 * hw=sim: the firmware on QEMU's netduinoplus2 (an STM32F405 without RCC, timers, GPIO or
 * encoders that work). USART1 is the link (interrupt-driven RX, polled TX: QEMU never
 * raises TXE's interrupt but always shows TXE set). The two motors and the robot are
 * simulated here, in float on the M4's FPU: the reduced dynamics of eq. 9 with the
 * unicycle kinematics of eq. 6, Table 1's parameters, RK4 at the 1 kHz tick, the same model
 * as drivers/sim/plant.py (without its friction, slip and odometry errors). USART2 carries
 * the floor pose out (SIM_POSE frames) and takes a start pose in (SIM_SET_POSE), both in the
 * link's framing: simulation plumbing that `wmrtrack emulate --firmware` reads.
 *
 * WMR_SIM_RIGHT_MOTOR_SIGN = -1 builds a robot whose right motor is wired backwards (the
 * encoder still counts the wheel's true direction): `link-check --torque-test` must find it.
 */
#include <math.h>

#include "../wmr_link.h"
#include "hw_common.h"
#include "stm32f4_regs.h"

#ifndef WMR_SIM_RIGHT_MOTOR_SIGN
#define WMR_SIM_RIGHT_MOTOR_SIGN 1
#endif

#define CORE_HZ 168000000u /* QEMU's STM32F405 runs SysTick at this fixed rate */
#define SIM_POSE 0xF0u     /* board → emulator: u32 t_us, f32 x, y, φ [m, rad], v, ω */
#define SIM_SET_POSE 0xF1u /* emulator → board: f32 x, y, φ: the robot is put there, at rest */
#define SUBSTEP_US 1000u /* [µs] RK4 step, as drivers/sim/plant.py's default 1 kHz */

/* Table 1 of the paper (control/model.py, RobotParams) */
#define R_WHEEL_M 0.025f
#define B_HALF_AXLE_M 0.105f
#define D_COM_M 0.08f
#define M_BODY_KG 10.0f
#define M_WHEEL_KG 1.0f
#define I_WHEEL_AXLE 3.75e-4f
#define I_BODY 0.2081f
#define I_WHEEL_DIAM 4.96e-4f
#define MOTOR_TORQUE_MAX_NM 5.0f /* what each motor can deliver (sim.motor_torque_max_nm) */

/* eq. 9 in (v, ω): M̄ = diag(MASS_V, INERTIA_W), V̄ v = (−c ω², c ω v), c = m_c d */
#define MASS_V (M_BODY_KG + 2.0f * M_WHEEL_KG + 2.0f * I_WHEEL_AXLE / (R_WHEEL_M * R_WHEEL_M))
#define INERTIA_W                                                                            \
    (M_BODY_KG * D_COM_M * D_COM_M + 2.0f * M_WHEEL_KG * B_HALF_AXLE_M * B_HALF_AXLE_M +   \
     I_BODY + 2.0f * I_WHEEL_DIAM +                                                         \
     2.0f * B_HALF_AXLE_M * B_HALF_AXLE_M * I_WHEEL_AXLE / (R_WHEEL_M * R_WHEEL_M))
#define CORIOLIS (M_BODY_KG * D_COM_M)

typedef struct {
    float x, y, phi, v, w;
} body_t;

static body_t body;
static float tau_r, tau_l; /* at the wheels, after the wiring */
static wmr_parser_t pose_parser;

static void usart_tx_polled(usart_t *u, const uint8_t *data, size_t len)
{
    for (size_t i = 0; i < len; i++) {
        for (uint32_t k = 0; !(u->SR & USART_SR_TXE); k++) {
            if (k == HW_TX_TIMEOUT_LOOPS) {
                return; /* never seen in QEMU; a stuck UART loses the frame, not the loop */
            }
        }
        u->DR = data[i];
    }
}

void hw_init(void)
{
    /* QEMU ignores RCC enables and baud rates; they are written as a board would */
    USART1->CR1 = USART_CR1_UE | USART_CR1_TE | USART_CR1_RE | USART_CR1_RXNEIE;
    USART2->CR1 = USART_CR1_UE | USART_CR1_TE | USART_CR1_RE;
    nvic_enable(USART1_IRQn, 1u);
    wmr_parser_init(&pose_parser);
    hw_systick_start(CORE_HZ);
}

void USART1_IRQHandler(void)
{
    while (USART1->SR & USART_SR_RXNE) {
        hw_rx_push((uint8_t)USART1->DR);
    }
}

size_t hw_link_write(const uint8_t *data, size_t len)
{
    usart_tx_polled(USART1, data, len);
    return len;
}

void hw_set_torque(float right_nm, float left_nm)
{
    float r = (float)WMR_SIM_RIGHT_MOTOR_SIGN * right_nm;
    tau_r = r > MOTOR_TORQUE_MAX_NM ? MOTOR_TORQUE_MAX_NM
                                    : (r < -MOTOR_TORQUE_MAX_NM ? -MOTOR_TORQUE_MAX_NM : r);
    tau_l = left_nm > MOTOR_TORQUE_MAX_NM
                ? MOTOR_TORQUE_MAX_NM
                : (left_nm < -MOTOR_TORQUE_MAX_NM ? -MOTOR_TORQUE_MAX_NM : left_nm);
}

/* ẋ = v cos φ, ẏ = v sin φ, φ̇ = ω (eq. 6); M̄ (v̇, ω̇) = B̄ τ − V̄ v (eq. 9) */
static body_t deriv(const body_t *s)
{
    float force = (tau_r + tau_l) / R_WHEEL_M;
    float moment = B_HALF_AXLE_M * (tau_r - tau_l) / R_WHEEL_M;
    float c = CORIOLIS * s->w;
    body_t d = {
        s->v * cosf(s->phi), s->v * sinf(s->phi), s->w,
        (force + c * s->w) / MASS_V, (moment - c * s->v) / INERTIA_W,
    };
    return d;
}

static body_t add(const body_t *s, const body_t *d, float h)
{
    body_t o = {s->x + h * d->x, s->y + h * d->y, s->phi + h * d->phi, s->v + h * d->v,
                s->w + h * d->w};
    return o;
}

static void rk4_step(float h)
{
    body_t k1 = deriv(&body);
    body_t s2 = add(&body, &k1, 0.5f * h);
    body_t k2 = deriv(&s2);
    body_t s3 = add(&body, &k2, 0.5f * h);
    body_t k3 = deriv(&s3);
    body_t s4 = add(&body, &k3, h);
    body_t k4 = deriv(&s4);
    float k = h / 6.0f;
    body.x += k * (k1.x + 2.0f * k2.x + 2.0f * k3.x + k4.x);
    body.y += k * (k1.y + 2.0f * k2.y + 2.0f * k3.y + k4.y);
    body.phi += k * (k1.phi + 2.0f * k2.phi + 2.0f * k3.phi + k4.phi);
    body.v += k * (k1.v + 2.0f * k2.v + 2.0f * k3.v + k4.v);
    body.w += k * (k1.w + 2.0f * k2.w + 2.0f * k3.w + k4.w);
}

static void pose_channel_poll(void)
{
    wmr_frame_t f;
    for (uint32_t n = 0; n < 64u && (USART2->SR & USART_SR_RXNE); n++) {
        if (wmr_parser_feed(&pose_parser, (uint8_t)USART2->DR, &f) && f.type == SIM_SET_POSE &&
            f.len == 12u) {
            body_t s = {wmr_get_f32(&f.payload[0]), wmr_get_f32(&f.payload[4]),
                        wmr_get_f32(&f.payload[8]), 0.0f, 0.0f};
            body = s;
        }
    }
}

static void send_pose(uint32_t t_us)
{
    uint8_t p[24];
    uint8_t wire[WMR_MAX_WIRE_LEN];
    wmr_put_u32(p, t_us);
    wmr_put_f32(&p[4], body.x);
    wmr_put_f32(&p[8], body.y);
    wmr_put_f32(&p[12], body.phi);
    wmr_put_f32(&p[16], body.v);
    wmr_put_f32(&p[20], body.w);
    size_t n = wmr_frame_encode(SIM_POSE, (uint16_t)(t_us / SUBSTEP_US), p, sizeof p, wire,
                                sizeof wire);
    usart_tx_polled(USART2, wire, n);
}

/* the tick (now_us - HW_TICK_US, now_us] in 1 ms RK4 steps, and the pose at its end: one
 * pose a tick (200 Hz, 6.6 KB/s), because every byte a QEMU USART sends is a system call of
 * the emulator's, and a pose a millisecond made QEMU lag on a busy host */
void hw_step(uint32_t now_us)
{
    pose_channel_poll();
    for (uint32_t k = 0; k < HW_TICK_US / SUBSTEP_US; k++) {
        rk4_step((float)SUBSTEP_US * 1e-6f);
    }
    send_pose(now_us);
}

/* eq. 18: ω_R = (v + bω)/r, ω_L = (v − bω)/r (the encoders see the wheels, not the wiring) */
void hw_wheel_speeds(float *right_radps, float *left_radps)
{
    *right_radps = (body.v + B_HALF_AXLE_M * body.w) / R_WHEEL_M;
    *left_radps = (body.v - B_HALF_AXLE_M * body.w) / R_WHEEL_M;
}
