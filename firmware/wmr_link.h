/*
 * wmr_link: the board side of the wmrtrack STM32 link codec (docs/protocol.md).
 *
 * COBS framing with 0x00 delimiters, CRC-16/CCITT-FALSE, frame build and a byte-at-a-time
 * stream parser, plus the TORQUE / TELEMETRY payload layouts. Written for a microcontroller:
 * no heap, no stdio, fixed buffers sized by the protocol's maximum frame; the parser's memory
 * is one wmr_parser_t whatever arrives on the line. Multi-byte fields are little-endian and
 * assembled byte by byte, so the code does not depend on the CPU's byte order or alignment.
 *
 * Checked on the host against tests/data/protocol_vectors.json, the vectors the Python codec
 * (drivers/protocol.py) must reproduce too: tests/test_protocol_c.py compiles
 * firmware/test_wmr_link.c with gcc and runs it.
 */
#ifndef WMR_LINK_H
#define WMR_LINK_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#define WMR_PROTOCOL_VERSION 1u
#define WMR_MAX_PAYLOAD 48u
#define WMR_HEADER_LEN 5u
#define WMR_CRC_LEN 2u
#define WMR_MIN_FRAME_LEN (WMR_HEADER_LEN + WMR_CRC_LEN)
#define WMR_MAX_FRAME_LEN (WMR_HEADER_LEN + WMR_MAX_PAYLOAD + WMR_CRC_LEN)
#define WMR_MAX_ENCODED_LEN (WMR_MAX_FRAME_LEN + 1u) /* one COBS code byte per < 254 bytes */
#define WMR_MAX_WIRE_LEN (WMR_MAX_ENCODED_LEN + 2u)  /* plus the leading and trailing 0x00 */
#define WMR_CRC_INIT 0xFFFFu

enum wmr_msg_type {
    WMR_HELLO = 0x01, WMR_ARM = 0x02, WMR_DISARM = 0x03, WMR_CLEAR_FAULT = 0x04,
    WMR_TORQUE = 0x05, WMR_HEARTBEAT = 0x06, WMR_PARAM_GET = 0x07, WMR_PARAM_SET = 0x08,
    WMR_HELLO_ACK = 0x81, WMR_ACK = 0x82, WMR_NACK = 0x83, WMR_TELEMETRY = 0x84,
    WMR_FAULT = 0x85, WMR_PARAM_VALUE = 0x86
};

#define WMR_TORQUE_PAYLOAD_LEN 8u
#define WMR_TELEMETRY_PAYLOAD_LEN 29u

/* CRC-16/CCITT-FALSE: poly 0x1021, init 0xFFFF, no reflection, no final xor. */
uint16_t wmr_crc16(const uint8_t *data, size_t len, uint16_t crc);

/* COBS-encode len bytes; returns the encoded length, or 0 if cap is too small. */
size_t wmr_cobs_encode(const uint8_t *src, size_t len, uint8_t *dst, size_t cap);

/* Decode one COBS block (no delimiter); returns false on a malformed block or short cap. */
bool wmr_cobs_decode(const uint8_t *src, size_t len, uint8_t *dst, size_t cap, size_t *out_len);

/* The wire bytes of one frame (0x00, COBS(header payload crc), 0x00); 0 on error. */
size_t wmr_frame_encode(uint8_t type, uint16_t seq, const uint8_t *payload, uint8_t len,
                        uint8_t *out, size_t cap);

typedef struct {
    uint8_t version;
    uint8_t type;
    uint16_t seq;
    uint8_t len;
    uint8_t payload[WMR_MAX_PAYLOAD];
} wmr_frame_t;

typedef struct {
    uint32_t frames;
    uint32_t bad_cobs;
    uint32_t bad_length;
    uint32_t bad_crc;
    uint32_t bad_version;
    uint32_t overflow; /* blocks longer than any frame, discarded up to the next 0x00 */
} wmr_stats_t;

typedef struct {
    uint8_t buf[WMR_MAX_ENCODED_LEN];
    size_t n;
    bool discarding;
    wmr_stats_t stats;
} wmr_parser_t;

void wmr_parser_init(wmr_parser_t *p);

/* Feed one received byte (e.g. from the UART RX interrupt's ring buffer). Returns true when
 * it completed a valid frame, which is then in *out. */
bool wmr_parser_feed(wmr_parser_t *p, uint8_t byte, wmr_frame_t *out);

/* Frames dropped so far (sum of the bad_* and overflow counters). */
uint32_t wmr_parser_dropped(const wmr_parser_t *p);

/* Little-endian field access; floats are IEEE-754 binary32. */
void wmr_put_u16(uint8_t *p, uint16_t v);
void wmr_put_u32(uint8_t *p, uint32_t v);
void wmr_put_f32(uint8_t *p, float v);
uint16_t wmr_get_u16(const uint8_t *p);
uint32_t wmr_get_u32(const uint8_t *p);
float wmr_get_f32(const uint8_t *p);

typedef struct {
    float right_nm;
    float left_nm;
} wmr_torque_t;

/* TORQUE payload → values; false if the frame is not a well-formed TORQUE. */
bool wmr_torque_unpack(const wmr_frame_t *f, wmr_torque_t *out);

typedef struct {
    uint32_t board_time_us;
    float right_radps;
    float left_radps;
    float tau_right_nm;
    float tau_left_nm;
    uint8_t state;
    uint16_t faults;
    uint16_t last_seq;
    uint32_t rx_errors;
} wmr_telemetry_t;

/* TELEMETRY values → payload (WMR_TELEMETRY_PAYLOAD_LEN bytes); returns that length. */
uint8_t wmr_telemetry_pack(const wmr_telemetry_t *t, uint8_t *payload);

#endif /* WMR_LINK_H */
