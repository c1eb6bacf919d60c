/*
 * The board's side of docs/protocol.md, sections 3 and 4: the state machine, the torque
 * watchdog, the session, telemetry on a fixed schedule, parameters, latched faults and the
 * reset report. Pure logic: no registers, no clock of its own. Time comes in as the board
 * time in µs (a wrapping uint32), bytes to send go out through the `send` callback, and the
 * torque to apply is read from `tau_*_nm` after each call. drivers/sim/emulated_board.py is
 * the same behaviour in Python; the conformance suite (tests/test_board_conformance.py)
 * holds both to it.
 */
#ifndef WMR_BOARD_H
#define WMR_BOARD_H

#include <stdbool.h>
#include <stdint.h>

#include "../wmr_link.h"

enum wmr_state { WMR_STATE_DISARMED = 0, WMR_STATE_ARMED = 1, WMR_STATE_FAULT = 2 };

enum wmr_fault {
    WMR_FAULT_WATCHDOG = 0x0001u,
    WMR_FAULT_BAD_TORQUE = 0x0002u,
    WMR_FAULT_SESSION_LOST = 0x0004u,
    WMR_FAULT_RESET = 0x0008u,
    WMR_FAULT_OVERCURRENT = 0x0100u,
    WMR_FAULT_UNDERVOLTAGE = 0x0200u
};

enum wmr_nack {
    WMR_NACK_UNKNOWN_TYPE = 1, WMR_NACK_BAD_LENGTH = 2, WMR_NACK_FAULT_LATCHED = 3,
    WMR_NACK_NOT_DISARMED = 4, WMR_NACK_UNKNOWN_PARAM = 5, WMR_NACK_BAD_VALUE = 6
};

enum wmr_param {
    WMR_PARAM_TORQUE_LIMIT_NM = 1, WMR_PARAM_WATCHDOG_S = 2, WMR_PARAM_TELEMETRY_RATE_HZ = 3,
    WMR_PARAM_SESSION_TIMEOUT_S = 4
};
#define WMR_N_PARAMS 4u

#define WMR_HARDWARE_TORQUE_MAX_NM 10.0f
#define WMR_FW_MAJOR 0u
#define WMR_FW_MINOR 2u
#define WMR_FW_PATCH 0u
#define WMR_BOARD_ID 0x574D5202u /* "WMR" 0x02: the C firmware (the Python board is ...01) */

typedef void (*wmr_send_fn)(const uint8_t *wire, size_t len);

typedef struct {
    wmr_parser_t parser;
    wmr_send_fn send;
    uint8_t state;
    uint16_t faults;
    uint16_t last_seq;
    uint16_t tx_seq;
    uint32_t malformed; /* valid frames whose message was unknown or the wrong size */
    uint32_t rx_lost;   /* bytes the hardware dropped before the parser saw them */
    float params[WMR_N_PARAMS + 1u]; /* indexed by enum wmr_param */
    float tau_right_nm; /* the torque to apply now (0 unless ARMED) */
    float tau_left_nm;
    bool session_open;
    uint32_t watchdog_deadline_us;
    uint32_t session_deadline_us;
    uint32_t telemetry_due_us;
} wmr_board_t;

/* Power-on state: DISARMED, faults = RESET (the reset report), default parameters. */
void wmr_board_init(wmr_board_t *b, wmr_send_fn send);

/* One received byte at board time now_us. */
void wmr_board_rx(wmr_board_t *b, uint8_t byte, uint32_t now_us);

/* The board's timers at now_us (watchdog, session, telemetry), with the wheels' speeds. */
void wmr_board_update(wmr_board_t *b, uint32_t now_us, float right_radps, float left_radps);

#endif /* WMR_BOARD_H */
