/* motor_model: see motor_model.h. */
#include "motor_model.h"

static float clamp_unit(float d)
{
    return d > 1.0f ? 1.0f : (d < -1.0f ? -1.0f : d);
}

float motor_duty_from_torque(const motor_model_t *m, float torque_nm, float speed_radps)
{
    float current_a = torque_nm / m->torque_constant_nm_per_a;
    if (m->current_mode) {
        return clamp_unit(current_a * m->resistance_ohm / m->supply_v);
    }
    float volts = m->resistance_ohm * current_a + m->back_emf_v_per_radps * speed_radps;
    return clamp_unit(volts / m->supply_v);
}

float motor_torque_from_duty(const motor_model_t *m, float duty, float speed_radps)
{
    float d = clamp_unit(duty);
    if (m->current_mode) {
        return m->torque_constant_nm_per_a * d * m->supply_v / m->resistance_ohm;
    }
    float current_a = (d * m->supply_v - m->back_emf_v_per_radps * speed_radps) /
                      m->resistance_ohm;
    return m->torque_constant_nm_per_a * current_a;
}
