/*
 * Torque ↔ H-bridge command for a brushed DC motor (hw=board), constants at the wheel
 * (after the gearbox):
 *   torque      τ = k_t i                      [N·m]   k_t torque constant [N·m/A]
 *   back-EMF    e = k_e ω                      [V]     k_e [V/(rad/s)] (= k_t in SI units)
 *   winding     V = R i + e                    [V]     R resistance [Ω]
 *   duty        d = V / V_supply ∈ [-1, 1]             (sign = direction)
 * Voltage mode (a plain H-bridge): d = (R τ / k_t + k_e ω) / V_supply, so the duty
 * compensates the back-EMF of the wheel's measured speed.
 * Current mode (a driver with its own current loop, whose reference is the duty): the
 * command is the current, d = (τ / k_t) / i_full_scale with i_full_scale = V_supply / R
 * (the stall current), and back-EMF is the driver's business.
 * Checked on the host against hand-worked numbers: tests/test_motor_model.py.
 */
#ifndef WMR_MOTOR_MODEL_H
#define WMR_MOTOR_MODEL_H

#include <stdbool.h>

typedef struct {
    float torque_constant_nm_per_a;  /* k_t */
    float back_emf_v_per_radps;      /* k_e */
    float resistance_ohm;            /* R */
    float supply_v;                  /* V_supply */
    bool current_mode;               /* false: voltage mode */
} motor_model_t;

/* The duty in [-1, 1] that makes torque_nm at wheel speed speed_radps (saturated). */
float motor_duty_from_torque(const motor_model_t *m, float torque_nm, float speed_radps);

/* The torque [N·m] a duty makes at speed_radps: the inverse, for checks and the host test. */
float motor_torque_from_duty(const motor_model_t *m, float duty, float speed_radps);

#endif /* WMR_MOTOR_MODEL_H */
