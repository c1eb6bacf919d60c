/* wmr_board: see wmr_board.h. Deadlines are compared by signed difference, so the 32-bit µs
 * clock may wrap (every 71.6 min) under a running session. */
#include "wmr_board.h"

#include <string.h>

static const float param_default[WMR_N_PARAMS + 1u] = {0.0f, 5.0f, 0.1f, 200.0f, 1.0f};
static const float param_lo[WMR_N_PARAMS + 1u] = {0.0f, 0.0f, 0.01f, 1.0f, 0.1f};
static const float param_hi[WMR_N_PARAMS + 1u] = {
    0.0f, WMR_HARDWARE_TORQUE_MAX_NM, 1.0f, 1000.0f, 10.0f};

static bool reached(uint32_t now_us, uint32_t deadline_us)
{
    return (int32_t)(now_us - deadline_us) >= 0;
}

static uint32_t seconds_to_us(float s)
{
    return (uint32_t)(s * 1e6f + 0.5f);
}

static bool is_finite(float v)
{
    return v == v && v - v == 0.0f; /* NaN fails the first, ±Inf the second */
}

static void send(wmr_board_t *b, uint8_t type, const uint8_t *payload, uint8_t len)
{
    uint8_t wire[WMR_MAX_WIRE_LEN];
    size_t n = wmr_frame_encode(type, b->tx_seq, payload, len, wire, sizeof wire);
    b->tx_seq++;
    if (n > 0) {
        b->send(wire, n);
    }
}

static void send_ack(wmr_board_t *b, uint16_t seq, uint8_t type)
{
    uint8_t p[3];
    wmr_put_u16(p, seq);
    p[2] = type;
    send(b, WMR_ACK, p, sizeof p);
}

static void send_nack(wmr_board_t *b, uint16_t seq, uint8_t type, uint8_t reason)
{
    uint8_t p[4];
    wmr_put_u16(p, seq);
    p[2] = type;
    p[3] = reason;
    send(b, WMR_NACK, p, sizeof p);
}

static void send_param(wmr_board_t *b, uint8_t param)
{
    uint8_t p[5];
    p[0] = param;
    wmr_put_f32(&p[1], b->params[param]);
    send(b, WMR_PARAM_VALUE, p, sizeof p);
}

static void zero_torque(wmr_board_t *b)
{
    b->tau_right_nm = 0.0f;
    b->tau_left_nm = 0.0f;
}

/* The one place a fault latches: torque 0, FAULT, and the FAULT message (sent once). */
static void latch(wmr_board_t *b, uint16_t fault, uint32_t now_us)
{
    uint8_t p[8];
    zero_torque(b);
    b->state = WMR_STATE_FAULT;
    b->faults |= fault;
    wmr_put_u32(p, now_us);
    wmr_put_u16(&p[4], b->faults);
    wmr_put_u16(&p[6], fault);
    send(b, WMR_FAULT, p, sizeof p);
}

void wmr_board_init(wmr_board_t *b, wmr_send_fn send_fn)
{
    memset(b, 0, sizeof *b);
    wmr_parser_init(&b->parser);
    b->send = send_fn;
    b->state = WMR_STATE_DISARMED;
    b->faults = WMR_FAULT_RESET; /* the reset report: latched until CLEAR_FAULT */
    memcpy(b->params, param_default, sizeof b->params);
}

/* The payload size each known host→board type must have; -1 for board→host types, which
 * the board refuses as UNKNOWN_TYPE when their size is right (as the Python board does). */
static int expected_len(uint8_t type, bool *host_type)
{
    *host_type = true;
    switch (type) {
    case WMR_HELLO: return 1;
    case WMR_ARM: case WMR_DISARM: case WMR_CLEAR_FAULT: case WMR_HEARTBEAT: return 0;
    case WMR_TORQUE: return 8;
    case WMR_PARAM_GET: return 1;
    case WMR_PARAM_SET: return 5;
    default: break;
    }
    *host_type = false;
    switch (type) {
    case WMR_HELLO_ACK: return 8;
    case WMR_ACK: return 3;
    case WMR_NACK: return 4;
    case WMR_TELEMETRY: return WMR_TELEMETRY_PAYLOAD_LEN;
    case WMR_FAULT: return 8;
    case WMR_PARAM_VALUE: return 5;
    default: return -2; /* no such type */
    }
}

static void on_param(wmr_board_t *b, const wmr_frame_t *f, bool set)
{
    uint8_t param = f->payload[0];
    if (param < 1u || param > WMR_N_PARAMS) {
        send_nack(b, f->seq, f->type, WMR_NACK_UNKNOWN_PARAM);
        return;
    }
    if (set) {
        float v = wmr_get_f32(&f->payload[1]);
        if (b->state == WMR_STATE_ARMED) {
            send_nack(b, f->seq, f->type, WMR_NACK_NOT_DISARMED);
            return;
        }
        bool ok = is_finite(v) && v <= param_hi[param] &&
                  (param == WMR_PARAM_TORQUE_LIMIT_NM ? v > 0.0f : v >= param_lo[param]);
        if (!ok) {
            send_nack(b, f->seq, f->type, WMR_NACK_BAD_VALUE);
            return;
        }
        b->params[param] = v;
    }
    send_param(b, param);
}

static void on_torque(wmr_board_t *b, const wmr_frame_t *f, uint32_t now_us)
{
    wmr_torque_t t;
    if (b->state != WMR_STATE_ARMED || !wmr_torque_unpack(f, &t)) {
        return; /* ignored, but it kept the session */
    }
    if (!is_finite(t.right_nm) || !is_finite(t.left_nm)) {
        latch(b, WMR_FAULT_BAD_TORQUE, now_us);
        return;
    }
    float lim = b->params[WMR_PARAM_TORQUE_LIMIT_NM];
    b->tau_right_nm = t.right_nm > lim ? lim : (t.right_nm < -lim ? -lim : t.right_nm);
    b->tau_left_nm = t.left_nm > lim ? lim : (t.left_nm < -lim ? -lim : t.left_nm);
    b->watchdog_deadline_us = now_us + seconds_to_us(b->params[WMR_PARAM_WATCHDOG_S]);
}

static void on_frame(wmr_board_t *b, const wmr_frame_t *f, uint32_t now_us)
{
    b->last_seq = f->seq;
    b->session_deadline_us = now_us + seconds_to_us(b->params[WMR_PARAM_SESSION_TIMEOUT_S]);
    if (!b->session_open) {
        b->session_open = true;
        b->telemetry_due_us = now_us;
    }
    bool host_type;
    int want = expected_len(f->type, &host_type);
    if (want == -2 || (int)f->len != want) {
        b->malformed++;
        send_nack(b, f->seq, f->type, want == -2 ? WMR_NACK_UNKNOWN_TYPE : WMR_NACK_BAD_LENGTH);
        return;
    }
    if (!host_type) {
        send_nack(b, f->seq, f->type, WMR_NACK_UNKNOWN_TYPE);
        return;
    }
    switch (f->type) {
    case WMR_TORQUE:
        on_torque(b, f, now_us);
        break;
    case WMR_HEARTBEAT:
        break; /* it kept the session above; it never feeds the watchdog */
    case WMR_HELLO: {
        uint8_t p[8] = {WMR_PROTOCOL_VERSION, WMR_FW_MAJOR, WMR_FW_MINOR, WMR_FW_PATCH};
        if (b->state == WMR_STATE_ARMED) { /* a (re)connected host has no torque intent yet */
            zero_torque(b);
            b->state = WMR_STATE_DISARMED;
        }
        wmr_put_u32(&p[4], WMR_BOARD_ID);
        send(b, WMR_HELLO_ACK, p, sizeof p);
        break;
    }
    case WMR_ARM:
        if (b->state == WMR_STATE_FAULT) {
            send_nack(b, f->seq, f->type, WMR_NACK_FAULT_LATCHED);
            break;
        }
        b->state = WMR_STATE_ARMED;
        b->watchdog_deadline_us = now_us + seconds_to_us(b->params[WMR_PARAM_WATCHDOG_S]);
        send_ack(b, f->seq, f->type);
        break;
    case WMR_DISARM:
        if (b->state == WMR_STATE_ARMED) {
            zero_torque(b);
            b->state = WMR_STATE_DISARMED;
        }
        send_ack(b, f->seq, f->type);
        break;
    case WMR_CLEAR_FAULT:
        if (b->state == WMR_STATE_FAULT) {
            b->state = WMR_STATE_DISARMED;
        }
        b->faults = 0;
        send_ack(b, f->seq, f->type);
        break;
    case WMR_PARAM_GET:
        on_param(b, f, false);
        break;
    case WMR_PARAM_SET:
        on_param(b, f, true);
        break;
    default:
        break;
    }
}

void wmr_board_rx(wmr_board_t *b, uint8_t byte, uint32_t now_us)
{
    wmr_frame_t f;
    if (wmr_parser_feed(&b->parser, byte, &f)) {
        on_frame(b, &f, now_us);
    }
}

void wmr_board_update(wmr_board_t *b, uint32_t now_us, float right_radps, float left_radps)
{
    if (b->state == WMR_STATE_ARMED && reached(now_us, b->watchdog_deadline_us)) {
        latch(b, WMR_FAULT_WATCHDOG, now_us);
    }
    if (b->session_open && reached(now_us, b->session_deadline_us)) {
        b->session_open = false;
        if (b->state == WMR_STATE_ARMED) {
            latch(b, WMR_FAULT_SESSION_LOST, now_us);
        }
    }
    if (b->session_open && reached(now_us, b->telemetry_due_us)) {
        wmr_telemetry_t t = {
            .board_time_us = now_us,
            .right_radps = right_radps,
            .left_radps = left_radps,
            .tau_right_nm = b->tau_right_nm,
            .tau_left_nm = b->tau_left_nm,
            .state = b->state,
            .faults = b->faults,
            .last_seq = b->last_seq,
            .rx_errors = wmr_parser_dropped(&b->parser) + b->malformed + b->rx_lost,
        };
        uint8_t p[WMR_TELEMETRY_PAYLOAD_LEN];
        send(b, WMR_TELEMETRY, p, wmr_telemetry_pack(&t, p));
        uint32_t period_us = seconds_to_us(1.0f / b->params[WMR_PARAM_TELEMETRY_RATE_HZ]);
        b->telemetry_due_us += period_us;
        if (reached(now_us, b->telemetry_due_us)) { /* fell behind: skip ahead, no burst */
            b->telemetry_due_us = now_us + period_us;
        }
    }
}
