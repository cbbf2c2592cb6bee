/* C vehicle-controller test of libfitam_bridge.a, built by gcc in CI (see run-c-test.sh).
 * Golden frames come from the Rust encoder (protocol::tests::speed_limit_layout_is_the_documented_one);
 * the CRC is cross-checked against an independent bitwise implementation written here. */
#include <stdio.h>
#include <string.h>

#include "fitam_bridge.h"

static int failures = 0;
#define CHECK(cond)                                                          \
    do {                                                                     \
        if (!(cond)) {                                                       \
            fprintf(stderr, "%s:%d: check failed: %s\n", __FILE__, __LINE__, #cond); \
            failures++;                                                      \
        }                                                                    \
    } while (0)
#define CHECK_RC(expr, want)                                                 \
    do {                                                                     \
        int32_t rc_ = (expr);                                                \
        if (rc_ != (want)) {                                                 \
            fprintf(stderr, "%s:%d: %s returned %d (%s), expected %d (%s)\n", __FILE__, __LINE__, #expr, \
                    rc_, fitam_error_name(rc_), (want), fitam_error_name(want)); \
            failures++;                                                      \
        }                                                                    \
    } while (0)

/* CRC-8/SAE-J1850, bit by bit, from the catalogue definition. */
static uint8_t crc8_reference(const uint8_t *d, size_t n) {
    uint8_t crc = 0xFF;
    for (size_t i = 0; i < n; i++) {
        crc ^= d[i];
        for (int b = 0; b < 8; b++) crc = (crc & 0x80) ? (uint8_t)((crc << 1) ^ 0x1D) : (uint8_t)(crc << 1);
    }
    return crc ^ 0xFF;
}

static void frame_for(uint16_t cmps, uint8_t counter, uint8_t out[8]) {
    fitam_speed_limit_t c = {cmps, FITAM_SOURCE_MAP, FITAM_REASON_FOOTPRINT, 20, counter, 0};
    CHECK_RC(fitam_encode_speed_limit(&c, out), FITAM_OK);
}

/* A statically allocated receiver, as a controller would keep it. */
static fitam_rx_t rx;

int main(void) {
    /* CRC: catalogue check value, and agreement with the reference on the frame layout. */
    CHECK(fitam_crc8_sae_j1850((const uint8_t *)"123456789", 9) == 0x4B);
    CHECK(crc8_reference((const uint8_t *)"123456789", 9) == 0x4B);

    /* Golden frame from the Rust encoder: 4.25 m/s, map, lookahead|unknown, 37 ms, counter 9. */
    const uint8_t golden[8] = {0xA9, 0x01, 0x00, 0x0C, 0x25, 0x00, 0x19, 0x5A};
    uint8_t with_id[9] = {0xA0, 0x02};
    memcpy(with_id + 2, golden, 7);
    CHECK(crc8_reference(with_id, 9) == golden[7]);
    fitam_speed_limit_t got;
    CHECK_RC(fitam_decode_speed_limit(FITAM_SPEED_LIMIT_ID, golden, 8, &got), FITAM_OK);
    CHECK(got.limit_cmps == 425 && got.source == FITAM_SOURCE_MAP);
    CHECK(got.reasons == (FITAM_REASON_LOOKAHEAD | FITAM_REASON_UNKNOWN_TERRAIN));
    CHECK(got.input_age_ms == 37 && got.counter == 9);
    uint8_t again[8];
    CHECK_RC(fitam_encode_speed_limit(&got, again), FITAM_OK);
    CHECK(memcmp(again, golden, 8) == 0);

    /* Typed rejections. */
    uint8_t bad[8];
    memcpy(bad, golden, 8);
    bad[0] ^= 0x01;
    CHECK_RC(fitam_decode_speed_limit(FITAM_SPEED_LIMIT_ID, bad, 8, &got), FITAM_ERR_BAD_CRC);
    CHECK_RC(fitam_decode_speed_limit(FITAM_HEARTBEAT_ID, golden, 8, &got), FITAM_ERR_UNEXPECTED_ID);
    CHECK_RC(fitam_decode_speed_limit(FITAM_SPEED_LIMIT_ID, golden, 7, &got), FITAM_ERR_WRONG_LENGTH);
    CHECK_RC(fitam_decode_speed_limit(FITAM_SPEED_LIMIT_ID, golden, 9, &got), FITAM_ERR_INVALID_ARGUMENT);
    CHECK_RC(fitam_decode_speed_limit(FITAM_SPEED_LIMIT_ID, NULL, 8, &got), FITAM_ERR_INVALID_ARGUMENT);
    memcpy(bad, golden, 8);
    bad[0] = 0x71; bad[1] = 0x17; /* 6001 */
    memcpy(with_id + 2, bad, 7);
    bad[7] = crc8_reference(with_id, 9);
    CHECK_RC(fitam_decode_speed_limit(FITAM_SPEED_LIMIT_ID, bad, 8, &got), FITAM_ERR_OUT_OF_RANGE);
    fitam_speed_limit_t too_fast = {6001, 0, 0, 0, 0, 0};
    CHECK_RC(fitam_encode_speed_limit(&too_fast, bad), FITAM_ERR_INVALID_ARGUMENT);

    /* Receiver: before init, the limit is 0 and frames are refused. */
    CHECK(fitam_rx_size() <= FITAM_RX_SIZE);
    uint8_t state = 99;
    CHECK(fitam_rx_limit(&rx, 0, &state) == 0 && state == FITAM_RX_NO_COMMAND);
    CHECK_RC(fitam_rx_on_frame(&rx, FITAM_SPEED_LIMIT_ID, golden, 8, 0, NULL), FITAM_ERR_INVALID_ARGUMENT);
    CHECK_RC(fitam_rx_init(&rx, 200, 50, 2), FITAM_OK);
    CHECK(fitam_rx_limit(&rx, 0, &state) == 50 && state == FITAM_RX_NO_COMMAND);

    uint8_t f[8];
    uint32_t t = 1000;
    for (uint8_t c = 0; c < 20; c++, t += 50) { /* wraps the counter past 15 */
        frame_for((uint16_t)(300 + c), c & 15, f);
        CHECK_RC(fitam_rx_on_frame(&rx, FITAM_SPEED_LIMIT_ID, f, 8, t, &got), FITAM_OK);
        CHECK(fitam_rx_limit(&rx, t, &state) == 300 + c && state == FITAM_RX_TRACKING);
    }
    /* Last accepted: counter 3 (19 & 15) at t = 1950. Replay it, then an older frame. */
    frame_for(319, 3, f);
    CHECK_RC(fitam_rx_on_frame(&rx, FITAM_SPEED_LIMIT_ID, f, 8, t, NULL), FITAM_ERR_REPEATED_COUNTER);
    frame_for(318, 2, f);
    CHECK_RC(fitam_rx_on_frame(&rx, FITAM_SPEED_LIMIT_ID, f, 8, t, NULL), FITAM_ERR_SKIPPED_COUNTER);
    /* One lost frame (counter 4) is tolerated with max_counter_delta 2; three are not. */
    frame_for(321, 5, f);
    CHECK_RC(fitam_rx_on_frame(&rx, FITAM_SPEED_LIMIT_ID, f, 8, t, NULL), FITAM_OK);
    frame_for(325, 9, f);
    CHECK_RC(fitam_rx_on_frame(&rx, FITAM_SPEED_LIMIT_ID, f, 8, t, NULL), FITAM_ERR_SKIPPED_COUNTER);
    frame_for(326, 10, f); /* the sender continued from 9: accepted */
    CHECK_RC(fitam_rx_on_frame(&rx, FITAM_SPEED_LIMIT_ID, f, 8, t, NULL), FITAM_OK);
    CHECK(fitam_rx_limit(&rx, t, NULL) == 326);
    CHECK(fitam_rx_rejected(&rx) == 3);

    /* No accepted frame for more than 200 ms: the safe limit; rejected frames do not help. */
    CHECK(fitam_rx_limit(&rx, t + 200, &state) == 326 && state == FITAM_RX_TRACKING);
    frame_for(326, 10, f);
    CHECK_RC(fitam_rx_on_frame(&rx, FITAM_SPEED_LIMIT_ID, f, 8, t + 150, NULL), FITAM_ERR_REPEATED_COUNTER);
    CHECK(fitam_rx_limit(&rx, t + 201, &state) == 50 && state == FITAM_RX_TIMED_OUT);

    /* Status frame back to the robot: applied 0.50 m/s, timed out, 4 rejected, last code 8. */
    uint8_t st[8];
    CHECK_RC(fitam_rx_status_frame(&rx, t + 201, st), FITAM_OK);
    CHECK(st[0] == 50 && st[1] == 0 && st[2] == FITAM_RX_TIMED_OUT && st[3] == 4 && st[4] == 8);
    CHECK(st[6] == 0x10);
    uint8_t sid[9] = {0xA2, 0x02};
    memcpy(sid + 2, st, 7);
    CHECK(st[7] == crc8_reference(sid, 9));

    if (failures) {
        fprintf(stderr, "fitam_bridge C test: %d check(s) failed\n", failures);
        return 1;
    }
    printf("fitam_bridge C test: all checks passed\n");
    return 0;
}
