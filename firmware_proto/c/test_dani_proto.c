/* C tests of the frame codec: the shared vectors (firmware_proto/vectors/NAME.vec) decode to the
 * same JSON lines as in Python and encode to the same bytes, plus API edge cases.
 * Usage: test_dani_proto VECTOR_DIR   (or "-": the vector files one after the other on stdin) */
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

/* A vector is checked as it is read, one expected line at a time, so that the test needs little
 * RAM: it also runs on a simulated ATmega2560 with 8 KB (avr/test_shim.c). */
#define MAX_STREAM 256 /* longest vector: 217 bytes */
#define VEC_LINE_MAX 520
#define EVENT_MAX 520 /* longest rendered event in the vectors: 489 characters */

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

static const uint8_t garbage[] = {0xFF, 0x13, 0x37, 0x42, 0x99};

/* Decoder events of one byte stream, taken one at a time. */
typedef struct cursor {
    dani_decoder_t dec;
    const uint8_t *parts[4]; /* the stream is parts[0] + ... + parts[3] */
    size_t lens[4];
    size_t part;
    size_t pos;
    int finished;
} cursor_t;

typedef struct vector {
    char name[64];
    int encode;
    int started;  /* the first expect line was read: the stream is complete */
    uint8_t stream[MAX_STREAM];
    size_t stream_len;
    int wrapped;  /* the stream ends in a delimiter: also check it wrapped in garbage */
    cursor_t plain;
    cursor_t wrap;
    int n_expect;
    size_t encoded; /* bytes of the stream matched by re-encoding the expected lines */
    unsigned seq;
} vector_t;

static void cursor_init(cursor_t *c)
{
    memset(c, 0, sizeof *c);
    dani_decoder_init(&c->dec);
}

/* The next event rendered as a JSON line into `line`; 0 when the stream is exhausted. */
static int cursor_next(cursor_t *c, char *line)
{
    dani_frame_t frame;
    dani_rx_t rx;
    size_t k;
    for (;;) {
        while (c->part < 4 && c->pos >= c->lens[c->part]) {
            c->part++;
            c->pos = 0;
        }
        if (c->part < 4) {
            rx = dani_decoder_push(&c->dec, c->parts[c->part][c->pos++], &frame);
        } else if (!c->finished) {
            c->finished = 1;
            rx = dani_decoder_finish(&c->dec);
        } else {
            return 0;
        }
        if (rx != DANI_RX_NONE) {
            k = dani_json_render(rx, &frame, line, EVENT_MAX);
            line[k] = '\0';
            return 1;
        }
    }
}

static char got[EVENT_MAX];

static void start_vector(vector_t *v)
{
    static const uint8_t zero = 0;
    v->started = 1;
    v->wrapped = v->stream_len > 0 && v->stream[v->stream_len - 1] == 0;
    cursor_init(&v->plain);
    v->plain.parts[0] = v->stream;
    v->plain.lens[0] = v->stream_len;
    /* Wrapped in garbage that can never decode: one "cobs" before, one "truncated" after. */
    cursor_init(&v->wrap);
    v->wrap.parts[0] = garbage;
    v->wrap.lens[0] = sizeof garbage;
    v->wrap.parts[1] = &zero;
    v->wrap.lens[1] = 1;
    v->wrap.parts[2] = v->stream;
    v->wrap.lens[2] = v->stream_len;
    v->wrap.parts[3] = garbage;
    v->wrap.lens[3] = sizeof garbage;
    if (v->wrapped) {
        CHECK(cursor_next(&v->wrap, got) &&
                  strcmp(got, "{\"kind\": \"bad\", \"reason\": \"cobs\"}") == 0,
              "%s wrapped", v->name);
    }
}

static void expect_line(vector_t *v, const char *expect)
{
    if (!v->started) {
        start_vector(v);
    }
    CHECK(cursor_next(&v->plain, got), "%s: %d events, expected more", v->name, v->n_expect);
    CHECK(strcmp(got, expect) == 0, "%s: event %d\n  got      %s\n  expected %s", v->name,
          v->n_expect, got, expect);
    if (v->wrapped) {
        CHECK(cursor_next(&v->wrap, got) && strcmp(got, expect) == 0, "%s wrapped: event %d",
              v->name, v->n_expect);
    }
    if (v->encode) {
        static dani_json_cmd_t cmd;
        uint8_t out[DANI_MAX_WIRE];
        char err[128];
        size_t n_wire = 0;
        int r = dani_json_parse(expect, strlen(expect), &cmd, err, sizeof err);
        CHECK(r == 1, "%s: parse: %s", v->name, err);
        if (r == 1) {
            if (cmd.has_seq) {
                v->seq = cmd.seq;
            }
            CHECK(dani_encode(cmd.msg_id, (uint8_t)v->seq, cmd.payload, cmd.payload_len, out,
                              sizeof out, &n_wire) == DANI_OK,
                  "%s: encode", v->name);
            CHECK(v->encoded + n_wire <= v->stream_len &&
                      memcmp(out, v->stream + v->encoded, n_wire) == 0,
                  "%s: encoded bytes differ at frame %d", v->name, v->n_expect);
            v->encoded += n_wire;
        }
    }
    v->n_expect++;
}

static void end_vector(vector_t *v)
{
    int extra = 0;
    if (!v->started) {
        start_vector(v);
    }
    while (cursor_next(&v->plain, got)) {
        extra++;
    }
    CHECK(extra == 0, "%s: %d events more than the %d expected", v->name, extra, v->n_expect);
    if (v->wrapped) {
        CHECK(cursor_next(&v->wrap, got) &&
                  strcmp(got, "{\"kind\": \"bad\", \"reason\": \"truncated\"}") == 0,
              "%s wrapped end", v->name);
        CHECK(!cursor_next(&v->wrap, got), "%s wrapped: events after the end", v->name);
    }
    if (v->encode) {
        CHECK(v->encoded == v->stream_len, "%s: encoded %u bytes of %u", v->name,
              (unsigned)v->encoded, (unsigned)v->stream_len);
    }
}

/* Read vectors from `f` (one or more .vec files one after the other); returns their count. */
static int run_stream(FILE *f)
{
    static char line[VEC_LINE_MAX];
    static vector_t v;
    int count = 0;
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
        } else if (strncmp(line, "hex ", 4) == 0) {
            const char *p = line + 4;
            CHECK(!v.started, "%s: hex after expect", v.name);
            while (p[0] && p[1]) {
                CHECK(v.stream_len < MAX_STREAM, "%s: stream longer than %u", v.name,
                      (unsigned)MAX_STREAM);
                if (v.stream_len >= MAX_STREAM) {
                    break;
                }
                v.stream[v.stream_len++] = (uint8_t)(hexval(p[0]) * 16 + hexval(p[1]));
                p += 2;
            }
        } else if (strncmp(line, "expect ", 7) == 0) {
            expect_line(&v, line + 7);
        } else if (strcmp(line, "end") == 0) {
            end_vector(&v);
            count++;
        }
    }
    return count;
}

#ifndef __AVR__
static int run_file(const char *dir, const char *file)
{
    char path[512];
    FILE *f;
    int count;
    snprintf(path, sizeof path, "%s/%s", dir, file);
    f = fopen(path, "r");
    if (f == NULL) {
        fprintf(stderr, "cannot open %s\n", path);
        failures++;
        return 0;
    }
    count = run_stream(f);
    fclose(f);
    return count;
}
#endif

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
        fprintf(stderr, "usage: test_dani_proto VECTOR_DIR|-\n");
        return 2;
    }
    test_api();
    if (strcmp(argv[1], "-") == 0) {
        vectors = run_stream(stdin);
    } else {
#ifdef __AVR__
        vectors = 0;
#else
        vectors = run_file(argv[1], "messages.vec") + run_file(argv[1], "hostile.vec");
#endif
    }
    CHECK(vectors >= 40, "read %d vectors", vectors);
    printf("test_dani_proto: %d vectors, %d checks, %d failures\n", vectors, checks, failures);
    return failures ? 1 : 0;
}
