/* dani_proto_cli decode|encode: the C twin of `python -m dani_hil.protocol decode|encode`.
 * decode: raw bytes on stdin -> one JSON line per frame / bad frame (identical to Python's).
 * encode: JSON lines on stdin -> wire frames on stdout. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "dani_json.h"
#include "dani_proto.h"

#define RAW_MAX (1u << 20)

static int emit(dani_rx_t rx, const dani_frame_t *frame)
{
    char line[DANI_JSON_LINE_MAX];
    size_t n = dani_json_render(rx, frame, line, sizeof line);
    if (n == 0) {
        return 0;
    }
    line[n] = '\n';
    return fwrite(line, 1, n + 1, stdout) == n + 1 ? 0 : -1;
}

static int decode(void)
{
    dani_decoder_t dec;
    dani_frame_t frame;
    unsigned char chunk[65536];
    size_t got;
    dani_decoder_init(&dec);
    while ((got = fread(chunk, 1, sizeof chunk, stdin)) > 0) {
        size_t i;
        for (i = 0; i < got; i++) {
            dani_rx_t rx = dani_decoder_push(&dec, chunk[i], &frame);
            if (rx != DANI_RX_NONE && emit(rx, &frame) < 0) {
                return 0; /* stdout closed: nothing more to do */
            }
        }
    }
    emit(dani_decoder_finish(&dec), &frame);
    return fflush(stdout) == 0 ? 0 : 1;
}

static int encode(void)
{
    char *line = malloc(2 * RAW_MAX + 64);
    uint8_t *raw = malloc(RAW_MAX);
    dani_json_cmd_t cmd;
    char err[256];
    unsigned seq = 0;
    unsigned long lineno = 0;
    int rc = 0;
    if (line == NULL || raw == NULL) {
        fprintf(stderr, "dani_proto_cli encode: error: out of memory\n");
        free(line);
        free(raw);
        return 1;
    }
    cmd.raw = raw;
    cmd.raw_size = RAW_MAX;
    while (fgets(line, (int)(2 * RAW_MAX + 64), stdin) != NULL) {
        size_t len = strlen(line);
        int r;
        lineno++;
        if (len > 0 && line[len - 1] != '\n' && !feof(stdin)) {
            fprintf(stderr, "dani_proto_cli encode: error: line %lu: line too long\n", lineno);
            rc = 1;
            break;
        }
        r = dani_json_parse(line, len, &cmd, err, sizeof err);
        if (r < 0) {
            fprintf(stderr, "dani_proto_cli encode: error: line %lu: %s\n", lineno, err);
            rc = 1;
            break;
        }
        if (r == 0) {
            continue;
        }
        if (cmd.kind == DANI_JSON_RAW) {
            fwrite(raw, 1, cmd.raw_len, stdout);
            continue;
        } else {
            uint8_t wire[DANI_MAX_WIRE];
            size_t n = 0;
            if (cmd.has_seq) {
                seq = cmd.seq;
            }
            if (dani_encode(cmd.msg_id, (uint8_t)seq, cmd.payload, cmd.payload_len, wire, sizeof wire,
                            &n) != DANI_OK) {
                fprintf(stderr, "dani_proto_cli encode: error: line %lu: cannot encode\n", lineno);
                rc = 1;
                break;
            }
            fwrite(wire, 1, n, stdout);
            seq = (seq + 1u) & 0xFFu;
        }
    }
    free(line);
    free(raw);
    if (fflush(stdout) != 0) {
        rc = 1;
    }
    return rc;
}

int main(int argc, char **argv)
{
    if (argc == 2 && strcmp(argv[1], "decode") == 0) {
        return decode();
    }
    if (argc == 2 && strcmp(argv[1], "encode") == 0) {
        return encode();
    }
    fprintf(stderr, "dani_proto_cli: error: usage: dani_proto_cli decode|encode\n");
    return 2;
}
