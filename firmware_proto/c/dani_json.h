/* JSON-lines form of frames for host tools (dani_proto_cli, tests); not part of the firmware.
 * Prints exactly what Python's dani_hil.protocol.jsonl prints, and parses the encoder's input
 * lines ({"msg": ..., "seq": ..., "fields": {...}} or {"kind": "raw", "hex": ...}). */
#ifndef DANI_JSON_H
#define DANI_JSON_H

#include <stddef.h>

#include "dani_proto.h"

/* Longest line dani_json_render() can produce (HELLO_ACK / LOG with every byte set). */
#define DANI_JSON_LINE_MAX 1024u

/* Render a decoder result (DANI_RX_FRAME with *frame, or a bad reason) as one JSON line
 * without the newline. Returns the length, or 0 for DANI_RX_NONE or a too small buffer. */
size_t dani_json_render(dani_rx_t rx, const dani_frame_t *frame, char *buf, size_t size);

typedef enum dani_json_kind { DANI_JSON_FRAME, DANI_JSON_RAW } dani_json_kind_t;

typedef struct dani_json_cmd {
    dani_json_kind_t kind;
    uint8_t msg_id;
    int has_seq;
    uint8_t seq;
    uint8_t payload[DANI_MAX_PAYLOAD];
    size_t payload_len;
    uint8_t *raw;      /* caller-provided buffer for "raw" lines */
    size_t raw_size;   /* its capacity */
    size_t raw_len;
} dani_json_cmd_t;

/* Parse one encoder input line. Returns 1 on success, 0 for an empty line, -1 on error with a
 * one-line message in err. */
int dani_json_parse(const char *line, size_t len, dani_json_cmd_t *cmd, char *err, size_t errsize);

#endif /* DANI_JSON_H */
