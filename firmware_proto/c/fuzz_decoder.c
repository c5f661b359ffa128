/* libFuzzer target: any byte stream through the byte-at-a-time decoder.
 * Checks that results are in range, that every good frame re-encodes to a frame that decodes
 * to the same message, and that the JSON renderer handles every result. A first byte of 'J'
 * sends the rest of the input to the encoder-side JSON parser instead. */
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "dani_json.h"
#include "dani_proto.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

static void check_reencode(const dani_frame_t *frame)
{
    uint8_t def_len;
    uint8_t extra;
    uint8_t wire[DANI_MAX_WIRE];
    size_t n = 0;
    size_t i;
    dani_decoder_t dec;
    dani_frame_t again;
    dani_rx_t rx = DANI_RX_NONE;
    if (!dani_msg_info(frame->msg_id, &def_len, &extra) || frame->len > def_len) {
        abort();
    }
    if (dani_encode(frame->msg_id, frame->seq, frame->payload, def_len, wire, sizeof wire, &n) !=
        DANI_OK) {
        abort();
    }
    dani_decoder_init(&dec);
    for (i = 0; i < n; i++) {
        rx = dani_decoder_push(&dec, wire[i], &again);
    }
    if (rx != DANI_RX_FRAME || again.msg_id != frame->msg_id || again.seq != frame->seq ||
        memcmp(again.payload, frame->payload, def_len) != 0) {
        abort();
    }
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    dani_decoder_t dec;
    dani_frame_t frame;
    char line[DANI_JSON_LINE_MAX];
    size_t i;
    uint32_t events = 0;
    if (size > 0 && data[0] == 'J') {
        static uint8_t raw[4096];
        char err[256];
        dani_json_cmd_t cmd;
        memset(&cmd, 0, sizeof cmd);
        cmd.raw = raw;
        cmd.raw_size = sizeof raw;
        (void)dani_json_parse((const char *)data + 1, size - 1, &cmd, err, sizeof err);
        return 0;
    }
    dani_decoder_init(&dec);
    for (i = 0; i <= size; i++) {
        dani_rx_t rx = i < size ? dani_decoder_push(&dec, data[i], &frame) : dani_decoder_finish(&dec);
        if ((unsigned)rx >= DANI_RX_REASONS) {
            abort();
        }
        if (rx == DANI_RX_NONE) {
            continue;
        }
        events++;
        if (dani_json_render(rx, &frame, line, sizeof line) == 0) {
            abort(); /* every result renders */
        }
        if (rx == DANI_RX_FRAME) {
            check_reencode(&frame);
        }
    }
    if (dec.frames + dec.bad_total != events) {
        abort();
    }
    return 0;
}
