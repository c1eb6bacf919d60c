/* wmr_link: see wmr_link.h. No heap, no recursion, no libc beyond memcpy/memset. */
#include "wmr_link.h"

#include <string.h>

uint16_t wmr_crc16(const uint8_t *data, size_t len, uint16_t crc)
{
    for (size_t i = 0; i < len; i++) {
        crc ^= (uint16_t)data[i] << 8;
        for (int b = 0; b < 8; b++) {
            crc = (crc & 0x8000u) ? (uint16_t)((crc << 1) ^ 0x1021u) : (uint16_t)(crc << 1);
        }
    }
    return crc;
}

size_t wmr_cobs_encode(const uint8_t *src, size_t len, uint8_t *dst, size_t cap)
{
    if (cap < 1u + len + len / 254u) {
        return 0;
    }
    size_t code_at = 0; /* where the current block's code byte goes */
    size_t o = 1;
    uint8_t code = 1;
    for (size_t i = 0; i < len; i++) {
        if (src[i] != 0) {
            dst[o++] = src[i];
            code++;
        }
        if (src[i] == 0 || code == 0xFF) {
            dst[code_at] = code;
            code = 1;
            code_at = o;
            /* canonical form: a full 0xFF block at the very end gets no empty block */
            if (src[i] == 0 || i + 1 < len) {
                o++;
            }
        }
    }
    if (code_at < o) {
        dst[code_at] = code;
    }
    return o;
}

bool wmr_cobs_decode(const uint8_t *src, size_t len, uint8_t *dst, size_t cap, size_t *out_len)
{
    if (len == 0) {
        return false;
    }
    size_t i = 0;
    size_t o = 0;
    for (;;) {
        uint8_t code = src[i];
        if (code == 0) {
            return false;
        }
        size_t end = i + code;
        if (end > len) {
            return false; /* the block runs past the end */
        }
        for (size_t k = i + 1; k < end; k++) {
            if (src[k] == 0 || o >= cap) {
                return false;
            }
            dst[o++] = src[k];
        }
        if (end == len) {
            *out_len = o;
            return true;
        }
        if (code != 0xFF) { /* implied zero between blocks */
            if (o >= cap) {
                return false;
            }
            dst[o++] = 0;
        }
        i = end;
    }
}

void wmr_put_u16(uint8_t *p, uint16_t v)
{
    p[0] = (uint8_t)v;
    p[1] = (uint8_t)(v >> 8);
}

void wmr_put_u32(uint8_t *p, uint32_t v)
{
    for (int k = 0; k < 4; k++) {
        p[k] = (uint8_t)(v >> (8 * k));
    }
}

void wmr_put_f32(uint8_t *p, float v)
{
    uint32_t bits;
    memcpy(&bits, &v, sizeof bits);
    wmr_put_u32(p, bits);
}

uint16_t wmr_get_u16(const uint8_t *p)
{
    return (uint16_t)(p[0] | (p[1] << 8));
}

uint32_t wmr_get_u32(const uint8_t *p)
{
    return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) |
           ((uint32_t)p[3] << 24);
}

float wmr_get_f32(const uint8_t *p)
{
    uint32_t bits = wmr_get_u32(p);
    float v;
    memcpy(&v, &bits, sizeof v);
    return v;
}

size_t wmr_frame_encode(uint8_t type, uint16_t seq, const uint8_t *payload, uint8_t len,
                        uint8_t *out, size_t cap)
{
    uint8_t raw[WMR_MAX_FRAME_LEN];
    if (len > WMR_MAX_PAYLOAD || cap < WMR_MAX_WIRE_LEN) {
        return 0;
    }
    raw[0] = WMR_PROTOCOL_VERSION;
    raw[1] = type;
    wmr_put_u16(&raw[2], seq);
    raw[4] = len;
    if (len > 0) {
        memcpy(&raw[WMR_HEADER_LEN], payload, len);
    }
    size_t n = WMR_HEADER_LEN + len;
    wmr_put_u16(&raw[n], wmr_crc16(raw, n, WMR_CRC_INIT));
    n += WMR_CRC_LEN;
    out[0] = 0;
    size_t enc = wmr_cobs_encode(raw, n, &out[1], cap - 2u);
    if (enc == 0) {
        return 0;
    }
    out[1 + enc] = 0;
    return enc + 2u;
}

void wmr_parser_init(wmr_parser_t *p)
{
    memset(p, 0, sizeof *p);
}

uint32_t wmr_parser_dropped(const wmr_parser_t *p)
{
    const wmr_stats_t *s = &p->stats;
    return s->bad_cobs + s->bad_length + s->bad_crc + s->bad_version + s->overflow;
}

/* Validate one complete block; the order of checks matches drivers/protocol.py. */
static bool accept_block(wmr_parser_t *p, wmr_frame_t *out)
{
    uint8_t raw[WMR_MAX_FRAME_LEN];
    size_t n = 0;
    if (!wmr_cobs_decode(p->buf, p->n, raw, sizeof raw, &n)) {
        /* a block that decodes to more than a frame is a length error, as in Python */
        uint8_t big[WMR_MAX_ENCODED_LEN];
        size_t m = 0;
        if (wmr_cobs_decode(p->buf, p->n, big, sizeof big, &m)) {
            p->stats.bad_length++;
        } else {
            p->stats.bad_cobs++;
        }
        return false;
    }
    if (n < WMR_MIN_FRAME_LEN || n > WMR_MAX_FRAME_LEN || raw[4] != n - WMR_MIN_FRAME_LEN) {
        p->stats.bad_length++;
        return false;
    }
    if (wmr_crc16(raw, n - WMR_CRC_LEN, WMR_CRC_INIT) != wmr_get_u16(&raw[n - WMR_CRC_LEN])) {
        p->stats.bad_crc++;
        return false;
    }
    if (raw[0] != WMR_PROTOCOL_VERSION) {
        p->stats.bad_version++;
        return false;
    }
    out->version = raw[0];
    out->type = raw[1];
    out->seq = wmr_get_u16(&raw[2]);
    out->len = raw[4];
    memcpy(out->payload, &raw[WMR_HEADER_LEN], out->len);
    p->stats.frames++;
    return true;
}

bool wmr_parser_feed(wmr_parser_t *p, uint8_t byte, wmr_frame_t *out)
{
    if (byte != 0) {
        if (p->discarding) {
            return false;
        }
        if (p->n == sizeof p->buf) { /* longer than any frame: drop it up to the next 0x00 */
            p->stats.overflow++;
            p->n = 0;
            p->discarding = true;
            return false;
        }
        p->buf[p->n++] = byte;
        return false;
    }
    bool got = false;
    if (p->discarding) {
        p->discarding = false;
    } else if (p->n > 0) { /* an empty block is idle fill */
        got = accept_block(p, out);
    }
    p->n = 0;
    return got;
}

bool wmr_torque_unpack(const wmr_frame_t *f, wmr_torque_t *out)
{
    if (f->type != WMR_TORQUE || f->len != WMR_TORQUE_PAYLOAD_LEN) {
        return false;
    }
    out->right_nm = wmr_get_f32(&f->payload[0]);
    out->left_nm = wmr_get_f32(&f->payload[4]);
    return true;
}

uint8_t wmr_telemetry_pack(const wmr_telemetry_t *t, uint8_t *payload)
{
    wmr_put_u32(&payload[0], t->board_time_us);
    wmr_put_f32(&payload[4], t->right_radps);
    wmr_put_f32(&payload[8], t->left_radps);
    wmr_put_f32(&payload[12], t->tau_right_nm);
    wmr_put_f32(&payload[16], t->tau_left_nm);
    payload[20] = t->state;
    wmr_put_u16(&payload[21], t->faults);
    wmr_put_u16(&payload[23], t->last_seq);
    wmr_put_u32(&payload[25], t->rx_errors);
    return WMR_TELEMETRY_PAYLOAD_LEN;
}
