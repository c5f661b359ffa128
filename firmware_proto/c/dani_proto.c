/* dani-hil protocol v1 frame codec; see dani_proto.h. C99, no malloc, no globals, no stdio. */
#include "dani_proto.h"

#include <string.h>

/* Nibble table for CRC-16/CCITT (poly 0x1021): 32 bytes of flash, 2 lookups per byte. */
static const uint16_t crc_nibble[16] = {
    0x0000u, 0x1021u, 0x2042u, 0x3063u, 0x4084u, 0x50A5u, 0x60C6u, 0x70E7u,
    0x8108u, 0x9129u, 0xA14Au, 0xB16Bu, 0xC18Cu, 0xD1ADu, 0xE1CEu, 0xF1EFu,
};

uint16_t dani_crc16(uint16_t crc, const uint8_t *data, size_t len)
{
    size_t i;
    for (i = 0; i < len; i++) {
        crc = (uint16_t)((crc << 4) ^ crc_nibble[((crc >> 12) ^ (data[i] >> 4)) & 0x0Fu]);
        crc = (uint16_t)((crc << 4) ^ crc_nibble[((crc >> 12) ^ (data[i] & 0x0Fu)) & 0x0Fu]);
    }
    return crc;
}

size_t dani_cobs_encode(const uint8_t *data, size_t len, uint8_t *out)
{
    size_t code_at = 0;
    size_t n = 1;
    uint8_t code = 1;
    size_t i;
    for (i = 0; i < len; i++) {
        if (data[i] == 0) {
            out[code_at] = code;
            code_at = n++;
            code = 1;
        } else {
            out[n++] = data[i];
            code++;
            if (code == 0xFFu) {
                out[code_at] = code;
                code_at = n++;
                code = 1;
            }
        }
    }
    out[code_at] = code;
    return n;
}

dani_result_t dani_encode(uint8_t msg_id, uint8_t seq, const uint8_t *payload, size_t len,
                          uint8_t *out, size_t out_size, size_t *out_len)
{
    uint8_t raw[DANI_MAX_FRAME];
    uint8_t def_len;
    uint8_t crc_extra;
    uint16_t crc;
    size_t n;
    if (out == NULL || out_len == NULL || (payload == NULL && len > 0)) {
        return DANI_E_ARG;
    }
    if (!dani_msg_info(msg_id, &def_len, &crc_extra)) {
        return DANI_E_UNKNOWN_ID;
    }
    if (len > def_len) {
        return DANI_E_LENGTH;
    }
    if (out_size < DANI_WIRE_SIZE(len)) {
        return DANI_E_BUFFER;
    }
    raw[0] = (uint8_t)DANI_PROTOCOL_VERSION;
    raw[1] = msg_id;
    raw[2] = seq;
    if (len > 0) {
        memcpy(raw + DANI_HEADER_SIZE, payload, len);
    }
    crc = dani_crc16(0xFFFFu, raw, DANI_HEADER_SIZE + len);
    crc = dani_crc16(crc, &crc_extra, 1);
    raw[DANI_HEADER_SIZE + len] = (uint8_t)(crc & 0xFFu);
    raw[DANI_HEADER_SIZE + len + 1] = (uint8_t)(crc >> 8);
    n = dani_cobs_encode(raw, DANI_HEADER_SIZE + len + DANI_CRC_SIZE, out);
    out[n++] = 0;
    *out_len = n;
    return DANI_OK;
}

static void reset_frame(dani_decoder_t *dec)
{
    dec->raw_len = 0;
    dec->enc_len = 0;
    dec->left = 0;
    dec->code = 0;
}

void dani_decoder_init(dani_decoder_t *dec)
{
    memset(dec, 0, sizeof *dec);
}

static dani_rx_t bad(dani_decoder_t *dec, dani_rx_t reason)
{
    dec->bad[reason]++;
    dec->bad_total++;
    return reason;
}

/* A complete COBS-decoded frame in dec->raw: check it the way the Python decoder does. */
static dani_rx_t check_frame(dani_decoder_t *dec, dani_frame_t *out)
{
    const uint8_t *raw = dec->raw;
    size_t n = dec->raw_len;
    size_t payload_len;
    uint8_t def_len;
    uint8_t crc_extra;
    uint16_t crc;
    if (n < DANI_HEADER_SIZE + DANI_CRC_SIZE) {
        return bad(dec, DANI_RX_BAD_TOO_SHORT);
    }
    if (!dani_msg_info(raw[1], &def_len, &crc_extra)) {
        return bad(dec, DANI_RX_BAD_UNKNOWN_ID);
    }
    crc = dani_crc16(0xFFFFu, raw, n - DANI_CRC_SIZE);
    crc = dani_crc16(crc, &crc_extra, 1);
    if (crc != (uint16_t)((unsigned)raw[n - 2] | ((unsigned)raw[n - 1] << 8))) {
        return bad(dec, DANI_RX_BAD_CRC);
    }
    if (raw[0] != DANI_PROTOCOL_VERSION) {
        return bad(dec, DANI_RX_BAD_VERSION);
    }
    payload_len = n - DANI_HEADER_SIZE - DANI_CRC_SIZE;
    if (payload_len > def_len) {
        return bad(dec, DANI_RX_BAD_LENGTH);
    }
    out->msg_id = raw[1];
    out->seq = raw[2];
    out->len = (uint8_t)payload_len;
    memcpy(out->payload, raw + DANI_HEADER_SIZE, payload_len);
    memset(out->payload + payload_len, 0, DANI_MAX_PAYLOAD - payload_len);
    if (dec->have_seq && out->seq != dec->expected_seq) {
        dec->seq_gaps++;
    }
    dec->have_seq = 1;
    dec->expected_seq = (uint8_t)(out->seq + 1u);
    dec->frames++;
    return DANI_RX_FRAME;
}

dani_rx_t dani_decoder_push(dani_decoder_t *dec, uint8_t byte, dani_frame_t *out)
{
    dani_rx_t result;
    if (byte == 0) {
        if (dec->discarding) {
            dec->discarding = 0;
            reset_frame(dec);
            return DANI_RX_NONE;
        }
        if (dec->enc_len == 0) {
            return DANI_RX_NONE; /* idle delimiter */
        }
        if (dec->left != 0 || dec->code == 0) {
            result = bad(dec, DANI_RX_BAD_COBS); /* a block runs past the delimiter */
        } else {
            result = check_frame(dec, out);
        }
        reset_frame(dec);
        return result;
    }
    if (dec->discarding) {
        return DANI_RX_NONE;
    }
    if (dec->enc_len >= DANI_MAX_ENCODED) {
        dec->discarding = 1;
        reset_frame(dec);
        return bad(dec, DANI_RX_BAD_OVERSIZE);
    }
    dec->enc_len++;
    if (dec->left == 0) {
        /* A code byte; the block before it ends in an implied zero unless its code was 0xFF. */
        if (dec->code != 0 && dec->code != 0xFFu) {
            dec->raw[dec->raw_len++] = 0;
        }
        dec->code = byte;
        dec->left = (uint8_t)(byte - 1u);
    } else {
        dec->raw[dec->raw_len++] = byte;
        dec->left--;
    }
    return DANI_RX_NONE;
}

dani_rx_t dani_decoder_finish(dani_decoder_t *dec)
{
    int partial = dec->enc_len != 0 && !dec->discarding;
    dec->discarding = 0;
    reset_frame(dec);
    return partial ? bad(dec, DANI_RX_BAD_TRUNCATED) : DANI_RX_NONE;
}

size_t dani_decoder_sizeof(void)
{
    return sizeof(dani_decoder_t);
}

const char *dani_rx_reason(dani_rx_t rx)
{
    switch (rx) {
    case DANI_RX_BAD_COBS: return "cobs";
    case DANI_RX_BAD_TOO_SHORT: return "too_short";
    case DANI_RX_BAD_OVERSIZE: return "oversize";
    case DANI_RX_BAD_UNKNOWN_ID: return "unknown_id";
    case DANI_RX_BAD_CRC: return "crc";
    case DANI_RX_BAD_VERSION: return "version";
    case DANI_RX_BAD_LENGTH: return "bad_length";
    case DANI_RX_BAD_TRUNCATED: return "truncated";
    case DANI_RX_NONE:
    case DANI_RX_FRAME:
    default: return "";
    }
}
