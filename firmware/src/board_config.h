/*
 * hw=board: the robot's wiring and motor constants. Placeholders for a 12 V brushed gear
 * motor: measure yours (docs/firmware.md, "First power-on") and rebuild.
 */
#ifndef WMR_BOARD_CONFIG_H
#define WMR_BOARD_CONFIG_H

#define BOARD_HSE_HZ 8000000u     /* the Discovery board's crystal */
#define BOARD_LINK_BAUD 921600u   /* docs/protocol.md, section 1 */
#define BOARD_PWM_HZ 20000u       /* above hearing */

/* motor model (motor_model.h), at the wheel, after the gearbox */
#define MOTOR_TORQUE_CONSTANT_NM_PER_A 0.6f
#define MOTOR_BACK_EMF_V_PER_RADPS 0.6f
#define MOTOR_RESISTANCE_OHM 2.0f
#define MOTOR_SUPPLY_V 12.0f
#define MOTOR_CURRENT_MODE 0      /* 1: the H-bridge regulates current from the duty */

/* encoders: edges a wheel revolution (lines × 4 × gear ratio) and the counting direction */
#define ENCODER_COUNTS_PER_REV 4096
#define ENCODER_SIGN_RIGHT 1
#define ENCODER_SIGN_LEFT (-1)    /* the left wheel is mirrored: forward counts down */
#define MOTOR_SIGN_RIGHT 1
#define MOTOR_SIGN_LEFT (-1)
#define SPEED_WINDOW_TICKS 5u     /* [ms] wheel speed is counts over this window */

#endif /* WMR_BOARD_CONFIG_H */
