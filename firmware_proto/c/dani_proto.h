/* dani-hil protocol v1: portable frame codec (C99, no malloc, no globals, no stdio).
 *
 * Wire frame (firmware_proto/PROTOCOL.md):
 *     COBS( version u8 | msg_id u8 | seq u8 | payload | crc16 LE ) 0x00
 * crc16 = CRC-16/CCITT-FALSE over version..payload, then over the message's CRC_EXTRA byte.
 *
 * Sending:   uint8_t p[DANI_MSG_SONAR_LEN], wire[DANI_WIRE_SIZE(DANI_MSG_SONAR_LEN)];
 *            dani_sonar_pack(&msg, p);
 *            dani_encode(DANI_MSG_SONAR_ID, seq, p, sizeof p, wire, sizeof wire, &n);
 * Receiving: dani_decoder_init(&dec); then for every received byte (e.g. in the UART ISR)
 *            r = dani_decoder_push(&dec, byte, &frame);
 *            r == DANI_RX_FRAME: frame.msg_id / frame.seq / frame.payload are valid;
 *            r >= DANI_RX_BAD_COBS: a bad frame (dani_rx_reason(r) names it).
 */
#ifndef DANI_PROTO_H
#define DANI_PROTO_H

#include <stddef.h>
#include <stdint.h>

#include "dani_msgs.h"

#define DANI_HEADER_SIZE 3u
#define DANI_CRC_SIZE 2u
/* Bytes on the wire (COBS overhead and delimiter included) for a payload of `len` bytes. */
#define DANI_WIRE_SIZE(len)                                                                    \
    ((len) + DANI_HEADER_SIZE + DANI_CRC_SIZE + ((len) + DANI_HEADER_SIZE + DANI_CRC_SIZE + 253u) / 254u + 1u)

/* Results of dani_encode(). */
typedef enum dani_result {
    DANI_OK = 0,
    DANI_E_ARG = -1,        /* NULL pointer */
    DANI_E_UNKNOWN_ID = -2, /* msg_id is not in the schema */
    DANI_E_LENGTH = -3,     /* payload longer than the message's definition */
    DANI_E_BUFFER = -4      /* output buffer smaller than DANI_WIRE_SIZE(len) */
} dani_result_t;

/* Results of dani_decoder_push() / dani_decoder_finish(). The bad reasons are in the order the
 * checks run and match the Python decoder's BAD_REASONS. */
typedef enum dani_rx {
    DANI_RX_NONE = 0,  /* byte consumed, nothing complete yet */
    DANI_RX_FRAME = 1, /* a good frame is in *out */
    DANI_RX_BAD_COBS = 2,
    DANI_RX_BAD_TOO_SHORT = 3,
    DANI_RX_BAD_OVERSIZE = 4,
    DANI_RX_BAD_UNKNOWN_ID = 5,
    DANI_RX_BAD_CRC = 6,
    DANI_RX_BAD_VERSION = 7,
    DANI_RX_BAD_LENGTH = 8,
    DANI_RX_BAD_TRUNCATED = 9
} dani_rx_t;
#define DANI_RX_REASONS 10u

typedef struct dani_frame {
    uint8_t msg_id;
    uint8_t seq;
    uint8_t len; /* payload bytes received; payload[len..definition length) are zero */
    uint8_t payload[DANI_MAX_PAYLOAD];
} dani_frame_t;

typedef struct dani_decoder {
    uint8_t raw[DANI_MAX_FRAME]; /* COBS-decoded bytes of the frame in progress */
    uint8_t raw_len;
    uint8_t enc_len;    /* encoded bytes since the last delimiter */
    uint8_t left;       /* data bytes left in the current COBS block */
    uint8_t code;       /* code byte of the current COBS block */
    uint8_t discarding; /* oversize: skip to the next delimiter */
    uint8_t have_seq;
    uint8_t expected_seq;
    uint32_t frames;
    uint32_t bad[DANI_RX_REASONS]; /* indexed by dani_rx_t; [0] and [1] stay 0 */
    uint32_t bad_total;
    uint32_t seq_gaps;
} dani_decoder_t;

/* CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF): dani_crc16(0xFFFF, "123456789", 9) == 0x29B1. */
uint16_t dani_crc16(uint16_t crc, const uint8_t *data, size_t len);

/* COBS-encode `len` bytes into `out` (room for len + len/254 + 1); returns bytes written. */
size_t dani_cobs_encode(const uint8_t *data, size_t len, uint8_t *out);

/* One complete frame, delimiter included, into `out`; *out_len gets its length. */
dani_result_t dani_encode(uint8_t msg_id, uint8_t seq, const uint8_t *payload, size_t len,
                          uint8_t *out, size_t out_size, size_t *out_len);

void dani_decoder_init(dani_decoder_t *dec);
/* Feed one received byte. Never fails; safe to call from an interrupt handler. */
dani_rx_t dani_decoder_push(dani_decoder_t *dec, uint8_t byte, dani_frame_t *out);
/* End of stream: DANI_RX_BAD_TRUNCATED if a frame was in progress, else DANI_RX_NONE. */
dani_rx_t dani_decoder_finish(dani_decoder_t *dec);

/* sizeof(dani_decoder_t), for bindings (the Python ctypes tests) that allocate one. */
size_t dani_decoder_sizeof(void);

/* "cobs", "too_short", ... for a bad result; "" otherwise. */
const char *dani_rx_reason(dani_rx_t rx);

#endif /* DANI_PROTO_H */
