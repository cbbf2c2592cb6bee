/*
 * fitam_bridge.h: the FITAM speed-limit CAN protocol, vehicle side, for C controllers.
 * Link with libfitam_bridge.a (cd firmware-bridge/ffi && cargo build --release): no_std,
 * no allocator, needs only memcpy/memset (and abort on Linux) from the C library.
 *
 * Frames: classic CAN, 11-bit ids, 8 bytes, little-endian fields (fitam_bridge.dbc):
 *   0x2A0 speed limit  (robot -> vehicle): [0-1] limit 0.01 m/s, 0..6000  [2] source
 *                      [3] reason bits  [4-5] input age ms  [6] counter | version << 4  [7] CRC
 *   0x2A1 heartbeat    (robot -> vehicle)
 *   0x2A2 vehicle status (vehicle -> robot): fitam_rx_status_frame
 * CRC-8/SAE-J1850 (poly 0x1D, init 0xFF, xorout 0xFF) over the id as 2 LE bytes, then bytes 0-6.
 *
 * Receiver rules: a command applies for timeout_ms after the last accepted frame, else the safe
 * limit; repeated counters, counter jumps above max_counter_delta and frames behind the last
 * accepted one are rejected. Times are a wrapping 32-bit millisecond tick.
 */
#ifndef FITAM_BRIDGE_H
#define FITAM_BRIDGE_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define FITAM_SPEED_LIMIT_ID    0x2A0u
#define FITAM_HEARTBEAT_ID      0x2A1u
#define FITAM_VEHICLE_STATUS_ID 0x2A2u
#define FITAM_FRAME_LEN         8u
#define FITAM_PROTOCOL_VERSION  1u
#define FITAM_LIMIT_MAX_CMPS    6000u /* 60.00 m/s */

/* Return codes: 0 or negative. -1..-7 decode errors, -8/-9 sequence errors. */
#define FITAM_OK                    0
#define FITAM_ERR_UNEXPECTED_ID    (-1)
#define FITAM_ERR_WRONG_LENGTH     (-2)
#define FITAM_ERR_BAD_CRC          (-3)
#define FITAM_ERR_VERSION          (-4)
#define FITAM_ERR_OUT_OF_RANGE     (-5)
#define FITAM_ERR_UNKNOWN_VALUE    (-6)
#define FITAM_ERR_RESERVED_BITS    (-7)
#define FITAM_ERR_REPEATED_COUNTER (-8)
#define FITAM_ERR_SKIPPED_COUNTER  (-9)
#define FITAM_ERR_INVALID_ARGUMENT (-10)

/* fitam_speed_limit_t.source */
#define FITAM_SOURCE_MAP         0u
#define FITAM_SOURCE_STALE_MAP   1u
#define FITAM_SOURCE_STALE_POSE  2u
#define FITAM_SOURCE_STARTUP     3u
#define FITAM_SOURCE_INPUT_FAULT 4u

/* fitam_speed_limit_t.reasons bits */
#define FITAM_REASON_VEHICLE_MAX     0x01u
#define FITAM_REASON_FOOTPRINT       0x02u
#define FITAM_REASON_LOOKAHEAD       0x04u
#define FITAM_REASON_UNKNOWN_TERRAIN 0x08u
#define FITAM_REASON_IMPASSABLE      0x10u
#define FITAM_REASON_OUTSIDE_MAP     0x20u

/* fitam_rx_limit state */
#define FITAM_RX_NO_COMMAND 0u
#define FITAM_RX_TRACKING   1u
#define FITAM_RX_TIMED_OUT  2u

typedef struct {
    uint16_t limit_cmps;   /* 0.01 m/s per unit */
    uint8_t source;        /* FITAM_SOURCE_* */
    uint8_t reasons;       /* FITAM_REASON_* bits */
    uint16_t input_age_ms; /* age of the sender's map/pose, 65535 = none or >= 65.5 s */
    uint8_t counter;       /* 0..15 */
    uint8_t reserved;
} fitam_speed_limit_t;

/* Receiver storage, owned by the caller (a static, typically); opaque. */
#define FITAM_RX_SIZE 64u
typedef struct {
    _Alignas(8) uint8_t opaque[FITAM_RX_SIZE];
} fitam_rx_t;

/* Checks one frame: id, length, CRC, version, ranges (no counter check). */
int32_t fitam_decode_speed_limit(uint32_t can_id, const uint8_t *data, uint8_t len, fitam_speed_limit_t *out);
/* Writes the 8 data bytes of a command (CRC included). */
int32_t fitam_encode_speed_limit(const fitam_speed_limit_t *cmd, uint8_t out[8]);
uint8_t fitam_crc8_sae_j1850(const uint8_t *data, size_t len);

size_t fitam_rx_size(void); /* <= FITAM_RX_SIZE */
/* timeout_ms: command validity; safe_limit_cmps: before the first command and after a timeout;
 * max_counter_delta 1..7: largest accepted counter jump (2 tolerates one lost frame). */
int32_t fitam_rx_init(fitam_rx_t *rx, uint32_t timeout_ms, uint16_t safe_limit_cmps, uint8_t max_counter_delta);
/* FITAM_OK: accepted (copied to out unless out is NULL); else why it was rejected. */
int32_t fitam_rx_on_frame(fitam_rx_t *rx, uint32_t can_id, const uint8_t *data, uint8_t len, uint32_t now_ms,
                          fitam_speed_limit_t *out);
/* The limit to apply now, 0.01 m/s; state gets FITAM_RX_* (state may be NULL). */
uint16_t fitam_rx_limit(fitam_rx_t *rx, uint32_t now_ms, uint8_t *state);
uint32_t fitam_rx_rejected(fitam_rx_t *rx);
/* The 8 data bytes of the next vehicle status frame (id FITAM_VEHICLE_STATUS_ID). */
int32_t fitam_rx_status_frame(fitam_rx_t *rx, uint32_t now_ms, uint8_t out[8]);
const char *fitam_error_name(int32_t code);

#ifdef __cplusplus
}
#endif

#endif /* FITAM_BRIDGE_H */
