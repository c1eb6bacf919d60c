/* Host test of wmr_link.c against the shared vectors (tests/data/protocol_vectors.json, fed
 * as lines by tests/test_protocol_c.py). Prints one line per failure and a summary; exits 1
 * if anything failed. Host-only: this file uses stdio, the codec does not. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "wmr_link.h"

static char line[1 << 16];
static int failures = 0;
static int checks = 0;

static size_t unhex(const char *s, uint8_t *out, size_t cap)
{
    if (strcmp(s, "-") == 0) {
        return 0;
    }
    size_t n = strlen(s) / 2;
    if (n > cap) {
        fprintf(stderr, "vector too long\n");
        exit(2);
    }
    for (size_t i = 0; i < n; i++) {
        unsigned v;
        sscanf(s + 2 * i, "%2x", &v);
        out[i] = (uint8_t)v;
    }
    return n;
}

static void check(int ok, const char *kind, int lineno)
{
    checks++;
    if (!ok) {
        failures++;
        printf("FAIL %s (input line %d)\n", kind, lineno);
    }
}

static float f32_from_bits(const char *hex)
{
    uint32_t bits = (uint32_t)strtoul(hex, NULL, 16);
    float v;
    memcpy(&v, &bits, sizeof v);
    return v;
}

int main(void)
{
    static uint8_t a[1 << 14], b[1 << 14], c[1 << 14];
    int lineno = 0;
    while (fgets(line, sizeof line, stdin)) {
        lineno++;
        char *kind = strtok(line, " \n");
        if (!kind) {
            continue;
        }
        if (strcmp(kind, "crc") == 0) {
            size_t n = unhex(strtok(NULL, " \n"), a, sizeof a);
            unsigned want = (unsigned)strtoul(strtok(NULL, " \n"), NULL, 16);
            check(wmr_crc16(a, n, WMR_CRC_INIT) == want, "crc", lineno);
        } else if (strcmp(kind, "cobs") == 0) {
            size_t n = unhex(strtok(NULL, " \n"), a, sizeof a);
            size_t m = unhex(strtok(NULL, " \n"), b, sizeof b);
            size_t e = wmr_cobs_encode(a, n, c, sizeof c);
            check(e == m && memcmp(c, b, m) == 0, "cobs encode", lineno);
            size_t d = 0;
            check(wmr_cobs_decode(b, m, c, sizeof c, &d) && d == n && memcmp(c, a, n) == 0,
                  "cobs decode", lineno);
        } else if (strcmp(kind, "frame") == 0) {
            uint8_t type = (uint8_t)atoi(strtok(NULL, " \n"));
            uint16_t seq = (uint16_t)atoi(strtok(NULL, " \n"));
            size_t n = unhex(strtok(NULL, " \n"), a, sizeof a);
            size_t m = unhex(strtok(NULL, " \n"), b, sizeof b);
            uint8_t wire[WMR_MAX_WIRE_LEN];
            size_t w = wmr_frame_encode(type, seq, a, (uint8_t)n, wire, sizeof wire);
            check(w == m && memcmp(wire, b, m) == 0, "frame encode", lineno);
            wmr_parser_t p;
            wmr_frame_t f;
            wmr_parser_init(&p);
            int got = 0;
            for (size_t i = 0; i < m; i++) {
                if (wmr_parser_feed(&p, b[i], &f)) {
                    got++;
                    check(f.type == type && f.seq == seq && f.len == n &&
                              memcmp(f.payload, a, n) == 0,
                          "frame parse", lineno);
                }
            }
            check(got == 1, "frame parse count", lineno);
        } else if (strcmp(kind, "stream") == 0) {
            size_t n = unhex(strtok(NULL, " \n"), a, sizeof a);
            unsigned dropped = (unsigned)atoi(strtok(NULL, " \n"));
            int count = atoi(strtok(NULL, " \n"));
            wmr_parser_t p;
            wmr_frame_t f;
            wmr_parser_init(&p);
            int got = 0;
            for (size_t i = 0; i < n; i++) {
                if (wmr_parser_feed(&p, a[i], &f)) {
                    got++;
                    uint8_t type = (uint8_t)atoi(strtok(NULL, " \n"));
                    uint16_t seq = (uint16_t)atoi(strtok(NULL, " \n"));
                    size_t k = unhex(strtok(NULL, " \n"), b, sizeof b);
                    check(got <= count && f.type == type && f.seq == seq && f.len == k &&
                              memcmp(f.payload, b, k) == 0,
                          "stream frame", lineno);
                }
            }
            check(got == count, "stream frame count", lineno);
            check(wmr_parser_dropped(&p) == dropped, "stream dropped count", lineno);
        } else if (strcmp(kind, "torque") == 0) {
            float r = f32_from_bits(strtok(NULL, " \n"));
            float l = f32_from_bits(strtok(NULL, " \n"));
            wmr_frame_t f = {.version = 1, .type = WMR_TORQUE, .seq = 0};
            f.len = (uint8_t)unhex(strtok(NULL, " \n"), f.payload, sizeof f.payload);
            wmr_torque_t t;
            check(wmr_torque_unpack(&f, &t) && memcmp(&t.right_nm, &r, 4) == 0 &&
                      memcmp(&t.left_nm, &l, 4) == 0,
                  "torque unpack", lineno);
        } else if (strcmp(kind, "telemetry") == 0) {
            wmr_telemetry_t t;
            t.board_time_us = (uint32_t)strtoul(strtok(NULL, " \n"), NULL, 10);
            t.right_radps = f32_from_bits(strtok(NULL, " \n"));
            t.left_radps = f32_from_bits(strtok(NULL, " \n"));
            t.tau_right_nm = f32_from_bits(strtok(NULL, " \n"));
            t.tau_left_nm = f32_from_bits(strtok(NULL, " \n"));
            t.state = (uint8_t)atoi(strtok(NULL, " \n"));
            t.faults = (uint16_t)atoi(strtok(NULL, " \n"));
            t.last_seq = (uint16_t)atoi(strtok(NULL, " \n"));
            t.rx_errors = (uint32_t)strtoul(strtok(NULL, " \n"), NULL, 10);
            size_t m = unhex(strtok(NULL, " \n"), b, sizeof b);
            uint8_t payload[WMR_TELEMETRY_PAYLOAD_LEN];
            check(wmr_telemetry_pack(&t, payload) == m && memcmp(payload, b, m) == 0,
                  "telemetry pack", lineno);
        } else {
            printf("FAIL unknown vector kind %s (input line %d)\n", kind, lineno);
            failures++;
        }
    }
    /* memory stays bounded whatever arrives: a megabyte without a delimiter */
    wmr_parser_t p;
    wmr_frame_t f;
    wmr_parser_init(&p);
    for (long i = 0; i < (1L << 20); i++) {
        (void)wmr_parser_feed(&p, (uint8_t)(i % 255 + 1), &f);
        if (p.n > sizeof p.buf) {
            failures++;
        }
    }
    check(p.stats.overflow == 1, "overflow counted once", 0);
    printf("%d checks, %d failures\n", checks, failures);
    return failures ? 1 : 0;
}
