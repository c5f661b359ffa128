/* C tests of the frame codec: the shared vectors (firmware_proto/vectors/NAME.vec) decode to the
 * same JSON lines as in Python and encode to the same bytes, plus API edge cases.
 * Usage: test_dani_proto VECTOR_DIR */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "dani_json.h"
#include "dani_proto.h"

static int failures;
static int checks;

#define CHECK(cond, ...)                                                                         \
    do {                                                                                         \
        checks++;                                                                                \
        if (!(cond)) {                                                                           \
            failures++;                                                                          \
            fprintf(stderr, "FAIL %s:%d: ", __FILE__, __LINE__);                                 \
            fprintf(stderr, __VA_ARGS__);                                                        \
            fprintf(stderr, "\n");                                                               \
        }                                                                                        \
    } while (0)

#define MAX_STREAM 8192
#define MAX_EXPECT 32

typedef struct vector {
    char name[128];
    int encode;
    uint8_t stream[MAX_STREAM];
    size_t stream_len;
    char expect[MAX_EXPECT][DANI_JSON_LINE_MAX];
    int n_expect;
} vector_t;

static int hexval(char c)
{
    if (c >= '0' && c <= '9') {
        return c - '0';
    }
    if (c >= 'a' && c <= 'f') {
        return c - 'a' + 10;
    }
    return -1;
}

/* Decode `len` bytes (then finish) into JSON lines; returns the line count. */
static int decode_lines(const uint8_t *data, size_t len, char out[][DANI_JSON_LINE_MAX], int max)
{
    dani_decoder_t dec;
    dani_frame_t frame;
    int n = 0;
    size_t i;
    dani_rx_t rx;
    dani_decoder_init(&dec);
    for (i = 0; i <= len; i++) {
        rx = i < len ? dani_decoder_push(&dec, data[i], &frame) : dani_decoder_finish(&dec);
        if (rx != DANI_RX_NONE && n < max) {
            size_t k = dani_json_render(rx, &frame, out[n], DANI_JSON_LINE_MAX);
            out[n][k] = '\0';
            n++;
        }
    }
    return n;
}

static char got[MAX_EXPECT + 4][DANI_JSON_LINE_MAX];

static void check_vector(const vector_t *v)
{
    int n = decode_lines(v->stream, v->stream_len, got, MAX_EXPECT + 4);
    int i;
    CHECK(n == v->n_expect, "%s: %d events, expected %d", v->name, n, v->n_expect);
    for (i = 0; i < n && i < v->n_expect; i++) {
        CHECK(strcmp(got[i], v->expect[i]) == 0, "%s: event %d\n  got      %s\n  expected %s", v->name,
              i, got[i], v->expect[i]);
    }
    /* Wrapped in garbage that can never decode: one "cobs" before, one "truncated" after. */
    if (v->stream_len > 0 && v->stream[v->stream_len - 1] == 0) {
        static uint8_t wrapped[MAX_STREAM + 16];
        static const uint8_t garbage[] = {0xFF, 0x13, 0x37, 0x42, 0x99};
        size_t w = 0;
        memcpy(wrapped, garbage, sizeof garbage);
        w += sizeof garbage;
        wrapped[w++] = 0;
        memcpy(wrapped + w, v->stream, v->stream_len);
        w += v->stream_len;
        memcpy(wrapped + w, garbage, sizeof garbage);
        w += sizeof garbage;
        n = decode_lines(wrapped, w, got, MAX_EXPECT + 4);
        CHECK(n == v->n_expect + 2, "%s wrapped: %d events", v->name, n);
        CHECK(n > 0 && strcmp(got[0], "{\"kind\": \"bad\", \"reason\": \"cobs\"}") == 0, "%s wrapped",
              v->name);
        CHECK(n > 0 && strcmp(got[n - 1], "{\"kind\": \"bad\", \"reason\": \"truncated\"}") == 0,
              "%s wrapped end", v->name);
        for (i = 0; i + 1 < n && i < v->n_expect; i++) {
            CHECK(strcmp(got[i + 1], v->expect[i]) == 0, "%s wrapped: event %d", v->name, i);
        }
    }
    if (v->encode) {
        uint8_t out[MAX_STREAM];
        size_t total = 0;
        unsigned seq = 0;
        for (i = 0; i < v->n_expect; i++) {
            dani_json_cmd_t cmd;
            char err[256];
            size_t n_wire = 0;
            int r = dani_json_parse(v->expect[i], strlen(v->expect[i]), &cmd, err, sizeof err);
            CHECK(r == 1, "%s: parse: %s", v->name, err);
            if (r != 1) {
                return;
            }
            if (cmd.has_seq) {
                seq = cmd.seq;
            }
            CHECK(dani_encode(cmd.msg_id, (uint8_t)seq, cmd.payload, cmd.payload_len, out + total,
                              sizeof out - total, &n_wire) == DANI_OK,
                  "%s: encode", v->name);
            total += n_wire;
        }
        CHECK(total == v->stream_len && memcmp(out, v->stream, total) == 0, "%s: encoded bytes differ",
              v->name);
    }
}

static int run_file(const char *dir, const char *file)
{
    char path[512];
    char line[4096];
    FILE *f;
    static vector_t v;
    int count = 0;
    snprintf(path, sizeof path, "%s/%s", dir, file);
    f = fopen(path, "r");
    if (f == NULL) {
        fprintf(stderr, "cannot open %s\n", path);
        failures++;
        return 0;
    }
    while (fgets(line, sizeof line, f) != NULL) {
        size_t len = strlen(line);
        while (len > 0 && (line[len - 1] == '\n' || line[len - 1] == '\r')) {
            line[--len] = '\0';
        }
        if (strncmp(line, "vector ", 7) == 0) {
            memset(&v, 0, sizeof v);
            strncpy(v.name, line + 7, sizeof v.name - 1);
        } else if (strcmp(line, "encode") == 0) {
            v.encode = 1;
        } else if (strncmp(line, "hex ", 4) == 0 || strcmp(line, "hex") == 0) {
            const char *p = line + 4;
            while (len > 4 && p[0] && p[1] && v.stream_len < MAX_STREAM) {
                v.stream[v.stream_len++] = (uint8_t)(hexval(p[0]) * 16 + hexval(p[1]));
                p += 2;
            }
        } else if (strncmp(line, "expect ", 7) == 0 && v.n_expect < MAX_EXPECT) {
            strncpy(v.expect[v.n_expect++], line + 7, DANI_JSON_LINE_MAX - 1);
        } else if (strcmp(line, "end") == 0) {
            check_vector(&v);
            count++;
        }
    }
    fclose(f);
    return count;
}

static void test_api(void)
{
    static const uint8_t check[] = "123456789";
    uint8_t payload[DANI_MSG_SONAR_LEN];
    uint8_t wire[DANI_WIRE_SIZE(DANI_MSG_SONAR_LEN)];
    size_t n = 0;
    size_t i;
    dani_sonar_t sonar = {123456u, -4500, 1234u, 0u};
    dani_sonar_t back;
    dani_truth_pose_t pose = {1u, -2147483647 - 1, 2147483647, -1};
    dani_truth_pose_t pose_back;
    uint8_t pose_bytes[DANI_MSG_TRUTH_POSE_LEN];
    dani_decoder_t dec;
    dani_frame_t frame;
    dani_rx_t rx = DANI_RX_NONE;

    CHECK(dani_crc16(0xFFFFu, check, 9) == 0x29B1u, "CRC-16/CCITT-FALSE check value");
    dani_sonar_pack(&sonar, payload);
    CHECK(dani_encode(DANI_MSG_SONAR_ID, 7, payload, sizeof payload, wire, sizeof wire, &n) == DANI_OK,
          "encode sonar");
    CHECK(n == sizeof wire, "DANI_WIRE_SIZE is exact for SONAR (%u vs %u)", (unsigned)n,
          (unsigned)sizeof wire);
    CHECK(dani_encode(DANI_MSG_SONAR_ID, 7, payload, sizeof payload, wire, sizeof wire - 1, &n) ==
              DANI_E_BUFFER,
          "short buffer");
    CHECK(dani_encode(200, 7, payload, sizeof payload, wire, sizeof wire, &n) == DANI_E_UNKNOWN_ID,
          "unknown id");
    CHECK(dani_encode(DANI_MSG_STOP_ID, 7, payload, 1, wire, sizeof wire, &n) == DANI_E_LENGTH,
          "payload too long");
    CHECK(dani_encode(DANI_MSG_STOP_ID, 7, NULL, 0, NULL, sizeof wire, &n) == DANI_E_ARG, "NULL out");
    CHECK(dani_encode(DANI_MSG_SONAR_ID, 9, payload, sizeof payload, wire, sizeof wire, &n) == DANI_OK,
          "encode again");
    dani_decoder_init(&dec);
    for (i = 0; i < n; i++) {
        rx = dani_decoder_push(&dec, wire[i], &frame);
        CHECK((i + 1 < n) == (rx == DANI_RX_NONE), "frame completes exactly at the delimiter");
    }
    CHECK(rx == DANI_RX_FRAME && frame.msg_id == DANI_MSG_SONAR_ID && frame.seq == 9, "decoded");
    dani_sonar_unpack(frame.payload, &back);
    CHECK(back.device_time_us == 123456u && back.servo_angle_cdeg == -4500 && back.range_mm == 1234u &&
              back.status == 0u,
          "sonar fields");
    CHECK(dec.frames == 1 && dec.bad_total == 0, "stats");
    dani_truth_pose_pack(&pose, pose_bytes);
    dani_truth_pose_unpack(pose_bytes, &pose_back);
    CHECK(pose_back.x_um == pose.x_um && pose_back.y_um == pose.y_um &&
              pose_back.yaw_urad == pose.yaw_urad,
          "signed extremes survive pack/unpack");
    /* Oversize: 1000 non-zero bytes give exactly one bad frame, then decoding resumes. */
    dani_decoder_init(&dec);
    {
        int bad = 0;
        for (i = 0; i < 1000; i++) {
            bad += dani_decoder_push(&dec, 0x01, &frame) != DANI_RX_NONE;
        }
        CHECK(bad == 1 && dec.bad[DANI_RX_BAD_OVERSIZE] == 1, "oversize reported once");
        CHECK(dani_decoder_push(&dec, 0, &frame) == DANI_RX_NONE, "delimiter ends the discard");
        for (i = 0; i < n; i++) {
            rx = dani_decoder_push(&dec, wire[i], &frame);
        }
        CHECK(rx == DANI_RX_FRAME, "resync after oversize");
    }
    CHECK(strcmp(dani_rx_reason(DANI_RX_BAD_LENGTH), "bad_length") == 0, "reason names");
}

int main(int argc, char **argv)
{
    int vectors;
    if (argc != 2) {
        fprintf(stderr, "usage: test_dani_proto VECTOR_DIR\n");
        return 2;
    }
    test_api();
    vectors = run_file(argv[1], "messages.vec") + run_file(argv[1], "hostile.vec");
    CHECK(vectors >= 40, "read %d vectors", vectors);
    printf("test_dani_proto: %d vectors, %d checks, %d failures\n", vectors, checks, failures);
    return failures ? 1 : 0;
}
