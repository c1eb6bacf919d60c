/*
 * The hardware layer the protocol core runs on. Two builds implement it:
 *   hw_sim.c   (hw=sim)   the QEMU netduinoplus2 machine: USART1 is the link, the motors and
 *                         the robot are simulated in float (eq. 9 + kinematics), USART2
 *                         carries the simulated floor pose;
 *   hw_board.c (hw=board) an STM32F405/F407 board: USART1 at 921 600 baud, TIM1 PWM to two
 *                         H-bridges, TIM3/TIM4 quadrature encoders, the motor model.
 * Time comes from SysTick only: one tick every HW_TICK_US, counted by the SysTick handler.
 * hw=board ticks every 1 ms. hw=sim ticks every 5 ms (the telemetry period): QEMU restarts
 * its SysTick late by some 0.1-0.4 ms on a busy host, every period, so a 1 ms tick loses a
 * quarter of wall time there while a 5 ms tick keeps it to ~3 %.
 */
#ifndef WMR_HW_H
#define WMR_HW_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#ifndef HW_TICK_US
#define HW_TICK_US 1000u /* [µs] SysTick period: the main loop's step */
#endif

/* Clocks, pins and peripherals; SysTick started. Every wait on a hardware flag has a
 * timeout (QEMU's RCC never reports ready): on a timeout hw=board runs on the 16 MHz HSI. */
void hw_init(void);

/* Milliseconds since start, as counted by the SysTick handler (wraps with uint32). */
uint32_t hw_ticks(void);

/* Sleep (WFI) until a tick after last_tick or a received byte. */
void hw_wait(uint32_t last_tick);

/* The next byte the link received, if any (from the RX interrupt's ring buffer). */
bool hw_link_read(uint8_t *byte);

/* Bytes the link RX ring had to drop because it was full. */
uint32_t hw_link_rx_overruns(void);

/* Queue bytes on the link; returns how many were taken (the rest are dropped). */
size_t hw_link_write(const uint8_t *data, size_t len);

/* Apply wheel torques [N·m] (already clamped by the protocol core). */
void hw_set_torque(float right_nm, float left_nm);

/* The tick that ended at now_us: integrate the simulated robot over it with the torque
 * applied through it (hw=sim) or read the encoders (hw=board). */
void hw_step(uint32_t now_us);

/* Wheel speeds [rad/s], + rolling forward, as the encoders see them. */
void hw_wheel_speeds(float *right_radps, float *left_radps);

#endif /* WMR_HW_H */
