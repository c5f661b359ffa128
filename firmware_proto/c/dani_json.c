/* JSON-lines rendering and parsing for host tools; see dani_json.h. */
#include "dani_json.h"

#include <stdarg.h>
#include <stdio.h>
#include <string.h>

#include "dani_msgs_table.h"

typedef struct out_buf {
    char *buf;
    size_t size;
    size_t len;
    int overflow;
} out_buf_t;

static void put(out_buf_t *o, const char *fmt, ...)
{
    va_list ap;
    int n;
    if (o->overflow) {
        return;
    }
    va_start(ap, fmt);
    n = vsnprintf(o->buf + o->len, o->size - o->len, fmt, ap);
    va_end(ap);
    if (n < 0 || (size_t)n >= o->size - o->len) {
        o->overflow = 1;
        return;
    }
    o->len += (size_t)n;
}

static long long read_field(const uint8_t *p, const dani_field_desc_t *f)
{
    uint32_t u = 0;
    unsigned i;
    for (i = 0; i < f->size; i++) {
        u |= (uint32_t)p[f->offset + i] << (8u * i);
    }
    switch (f->type) {
    case DANI_T_I8: return (u & 0x80u) ? (long long)u - 0x100LL : (long long)u;
    case DANI_T_I16: return (u & 0x8000u) ? (long long)u - 0x10000LL : (long long)u;
    case DANI_T_I32: return (u & 0x80000000u) ? (long long)u - 0x100000000LL : (long long)u;
    case DANI_T_U8:
    case DANI_T_U16:
    case DANI_T_U32:
    case DANI_T_BYTES:
    default: return (long long)u;
    }
}

size_t dani_json_render(dani_rx_t rx, const dani_frame_t *frame, char *buf, size_t size)
{
    out_buf_t o;
    const dani_msg_desc_t *m;
    unsigned i;
    unsigned k;
    o.buf = buf;
    o.size = size;
    o.len = 0;
    o.overflow = size == 0;
    if (rx == DANI_RX_NONE) {
        return 0;
    }
    if (rx != DANI_RX_FRAME) {
        put(&o, "{\"kind\": \"bad\", \"reason\": \"%s\"}", dani_rx_reason(rx));
        return o.overflow ? 0 : o.len;
    }
    m = dani_msg_by_id(frame->msg_id);
    if (m == NULL) {
        return 0;
    }
    put(&o, "{\"kind\": \"frame\", \"seq\": %u, \"msg\": \"%s\", \"fields\": {", frame->seq, m->name);
    for (i = 0; i < m->n_fields; i++) {
        const dani_field_desc_t *f = &m->fields[i];
        put(&o, "%s\"%s\": ", i ? ", " : "", f->name);
        if (f->type == DANI_T_BYTES) {
            unsigned n = f->size;
            while (n > 0 && frame->payload[f->offset + n - 1] == 0) {
                n--; /* NUL padding is not part of the value */
            }
            put(&o, "\"");
            for (k = 0; k < n; k++) {
                put(&o, "%02x", frame->payload[f->offset + k]);
            }
            put(&o, "\"");
        } else {
            /* long, not long long: every field fits 32 bits, and avr-libc's printf has no %lld */
            long long v = read_field(frame->payload, f);
            if (v < 0) {
                put(&o, "%ld", (long)v);
            } else {
                put(&o, "%lu", (unsigned long)v);
            }
        }
    }
    put(&o, "}}");
    return o.overflow ? 0 : o.len;
}

/* ---- a small JSON reader: objects, strings, integers; other values are skipped ---- */

typedef struct reader {
    const char *p;
    const char *end;
    char *err;
    size_t errsize;
    int failed;
} reader_t;

static int fail(reader_t *r, const char *fmt, ...)
{
    va_list ap;
    if (!r->failed) {
        va_start(ap, fmt);
        vsnprintf(r->err, r->errsize, fmt, ap);
        va_end(ap);
        r->failed = 1;
    }
    return -1;
}

static void skip_ws(reader_t *r)
{
    while (r->p < r->end && (*r->p == ' ' || *r->p == '\t' || *r->p == '\n' || *r->p == '\r')) {
        r->p++;
    }
}

static int expect_char(reader_t *r, char c)
{
    skip_ws(r);
    if (r->p >= r->end || *r->p != c) {
        return fail(r, "invalid JSON: expected '%c'", c);
    }
    r->p++;
    return 0;
}

/* A string into out (NUL-terminated); simple escapes only. */
static int read_string(reader_t *r, char *out, size_t size)
{
    size_t n = 0;
    if (expect_char(r, '"') < 0) {
        return -1;
    }
    while (r->p < r->end && *r->p != '"') {
        char c = *r->p++;
        if (c == '\\') {
            if (r->p >= r->end) {
                break;
            }
            c = *r->p++;
            switch (c) {
            case '"':
            case '\\':
            case '/': break;
            case 'n': c = '\n'; break;
            case 't': c = '\t'; break;
            default: return fail(r, "unsupported escape \\%c in a string", c);
            }
        }
        if (n + 1 >= size) {
            return fail(r, "string too long");
        }
        out[n++] = c;
    }
    if (r->p >= r->end) {
        return fail(r, "invalid JSON: unterminated string");
    }
    r->p++;
    out[n] = '\0';
    return 0;
}

typedef enum value_type { V_INT, V_STRING, V_OTHER } value_type_t;

/* Classify the next value without consuming it. */
static value_type_t peek_value(reader_t *r)
{
    const char *q;
    skip_ws(r);
    if (r->p >= r->end) {
        return V_OTHER;
    }
    if (*r->p == '"') {
        return V_STRING;
    }
    q = r->p;
    if (*q == '-') {
        q++;
    }
    if (q >= r->end || *q < '0' || *q > '9') {
        return V_OTHER;
    }
    while (q < r->end && *q >= '0' && *q <= '9') {
        q++;
    }
    if (q < r->end && (*q == '.' || *q == 'e' || *q == 'E')) {
        return V_OTHER;
    }
    return V_INT;
}

static int read_int(reader_t *r, long long *value)
{
    int neg = 0;
    long long v = 0;
    int digits = 0;
    skip_ws(r);
    if (r->p < r->end && *r->p == '-') {
        neg = 1;
        r->p++;
    }
    while (r->p < r->end && *r->p >= '0' && *r->p <= '9') {
        if (v > 1000000000000LL) {
            return fail(r, "integer out of range");
        }
        v = v * 10 + (*r->p - '0');
        r->p++;
        digits++;
    }
    if (!digits) {
        return fail(r, "invalid JSON: expected an integer");
    }
    *value = neg ? -v : v;
    return 0;
}

static int skip_value(reader_t *r, int depth)
{
    skip_ws(r);
    if (depth > 32 || r->p >= r->end) {
        return fail(r, "invalid JSON value");
    }
    if (*r->p == '"') {
        /* skip a string of any length */
        r->p++;
        while (r->p < r->end && *r->p != '"') {
            if (*r->p == '\\') {
                r->p++;
            }
            r->p++;
        }
        if (r->p >= r->end) {
            return fail(r, "invalid JSON: unterminated string");
        }
        r->p++;
        return 0;
    }
    if (*r->p == '{' || *r->p == '[') {
        char close = *r->p == '{' ? '}' : ']';
        r->p++;
        skip_ws(r);
        if (r->p < r->end && *r->p == close) {
            r->p++;
            return 0;
        }
        for (;;) {
            if (close == '}') {
                if (skip_value(r, depth + 1) < 0 || expect_char(r, ':') < 0) {
                    return -1;
                }
            }
            if (skip_value(r, depth + 1) < 0) {
                return -1;
            }
            skip_ws(r);
            if (r->p < r->end && *r->p == ',') {
                r->p++;
                continue;
            }
            return expect_char(r, close);
        }
    }
    /* number, true, false, null */
    if (!(*r->p == '-' || (*r->p >= '0' && *r->p <= '9') || *r->p == 't' || *r->p == 'f' ||
          *r->p == 'n')) {
        return fail(r, "invalid JSON value");
    }
    while (r->p < r->end && *r->p != ',' && *r->p != '}' && *r->p != ']' && *r->p != ' ') {
        r->p++;
    }
    return 0;
}

static int hex_nibble(char c)
{
    if (c >= '0' && c <= '9') {
        return c - '0';
    }
    if (c >= 'a' && c <= 'f') {
        return c - 'a' + 10;
    }
    if (c >= 'A' && c <= 'F') {
        return c - 'A' + 10;
    }
    return -1;
}

/* Hex text to bytes; returns the byte count or -1. */
static long decode_hex(const char *text, uint8_t *out, size_t size)
{
    size_t n = 0;
    while (*text) {
        int hi;
        int lo;
        if (*text == ' ') {
            text++;
            continue;
        }
        hi = hex_nibble(text[0]);
        lo = hi < 0 ? -1 : hex_nibble(text[1]);
        if (hi < 0 || lo < 0 || n >= size) {
            return -1;
        }
        out[n++] = (uint8_t)((hi << 4) | lo);
        text += 2;
    }
    return (long)n;
}

/* The parser keeps every field of a line on the stack; an 8-bit MCU running the tests (8 KB of
 * RAM) builds with smaller limits, enough for the schema's longest message. */
#ifndef DANI_JSON_MAX_FIELDS
#define DANI_JSON_MAX_FIELDS 32
#endif
#ifndef DANI_JSON_FIELD_TEXT
#define DANI_JSON_FIELD_TEXT 160
#endif
#ifndef DANI_JSON_NAME_MAX
#define DANI_JSON_NAME_MAX 64
#endif
#define MAX_JSON_FIELDS DANI_JSON_MAX_FIELDS
#define FIELD_TEXT DANI_JSON_FIELD_TEXT

typedef struct field_value {
    char name[DANI_JSON_NAME_MAX];
    value_type_t type;
    long long number;
    char text[FIELD_TEXT];
} field_value_t;

static void range_of(dani_field_type_t t, long long *lo, long long *hi)
{
    switch (t) {
    case DANI_T_U8: *lo = 0; *hi = 0xFF; break;
    case DANI_T_U16: *lo = 0; *hi = 0xFFFF; break;
    case DANI_T_U32: *lo = 0; *hi = 0xFFFFFFFFLL; break;
    case DANI_T_I8: *lo = -0x80; *hi = 0x7F; break;
    case DANI_T_I16: *lo = -0x8000L; *hi = 0x7FFF; break; /* -0x8000 is unsigned with 16-bit int */
    case DANI_T_I32: *lo = -0x80000000LL; *hi = 0x7FFFFFFF; break;
    case DANI_T_BYTES:
    default: *lo = 0; *hi = 0; break;
    }
}

static int read_fields(reader_t *r, field_value_t *vals, int *count)
{
    *count = 0;
    if (expect_char(r, '{') < 0) {
        return -1;
    }
    skip_ws(r);
    if (r->p < r->end && *r->p == '}') {
        r->p++;
        return 0;
    }
    for (;;) {
        field_value_t *v;
        if (*count >= MAX_JSON_FIELDS) {
            return fail(r, "too many fields");
        }
        v = &vals[(*count)++];
        if (read_string(r, v->name, sizeof v->name) < 0 || expect_char(r, ':') < 0) {
            return -1;
        }
        v->type = peek_value(r);
        if (v->type == V_INT) {
            if (read_int(r, &v->number) < 0) {
                return -1;
            }
        } else if (v->type == V_STRING) {
            if (read_string(r, v->text, sizeof v->text) < 0) {
                return -1;
            }
        } else if (skip_value(r, 1) < 0) {
            return -1;
        }
        skip_ws(r);
        if (r->p < r->end && *r->p == ',') {
            r->p++;
            continue;
        }
        return expect_char(r, '}');
    }
}

static int build_payload(reader_t *r, const dani_msg_desc_t *m, field_value_t *vals, int count,
                         dani_json_cmd_t *cmd)
{
    unsigned i;
    int k;
    memset(cmd->payload, 0, sizeof cmd->payload);
    cmd->payload_len = m->len;
    for (k = 0; k < count; k++) {
        int known = 0;
        for (i = 0; i < m->n_fields; i++) {
            known |= strcmp(m->fields[i].name, vals[k].name) == 0;
        }
        if (!known) {
            return fail(r, "%s: unknown field %s", m->name, vals[k].name);
        }
    }
    for (i = 0; i < m->n_fields; i++) {
        const dani_field_desc_t *f = &m->fields[i];
        const field_value_t *v = NULL;
        for (k = 0; k < count; k++) {
            if (strcmp(vals[k].name, f->name) == 0) {
                v = &vals[k]; /* the last duplicate wins, as in Python's json */
            }
        }
        if (v == NULL) {
            return fail(r, "%s: missing field %s", m->name, f->name);
        }
        if (f->type == DANI_T_BYTES) {
            uint8_t tmp[FIELD_TEXT];
            long n;
            if (v->type != V_STRING) {
                return fail(r, "%s.%s must be a hex string", m->name, f->name);
            }
            n = decode_hex(v->text, tmp, sizeof tmp);
            if (n < 0) {
                return fail(r, "%s.%s is not valid hex", m->name, f->name);
            }
            while (n > 0 && tmp[n - 1] == 0) {
                n--;
            }
            if ((unsigned long)n > f->size) {
                return fail(r, "%s.%s is %ld bytes, at most %u fit", m->name, f->name, n, f->size);
            }
            memcpy(cmd->payload + f->offset, tmp, (size_t)n);
        } else {
            long long lo;
            long long hi;
            uint32_t u;
            unsigned b;
            if (v->type != V_INT) {
                return fail(r, "%s.%s must be an int", m->name, f->name);
            }
            range_of(f->type, &lo, &hi);
            if (v->number < lo || v->number > hi) {
                return fail(r, "%s.%s = %lld is out of range (%lld..%lld)", m->name, f->name,
                            v->number, lo, hi);
            }
            u = (uint32_t)(v->number & 0xFFFFFFFFLL);
            for (b = 0; b < f->size; b++) {
                cmd->payload[f->offset + b] = (uint8_t)(u >> (8u * b));
            }
        }
    }
    return 0;
}

int dani_json_parse(const char *line, size_t len, dani_json_cmd_t *cmd, char *err, size_t errsize)
{
    reader_t r;
    char key[32];
    char kind[16] = "frame";
    char msg[64] = "";
    int have_msg = 0;
    int have_hex = 0;
    long long seq = 0;
    field_value_t vals[MAX_JSON_FIELDS];
    int nvals = 0;
    const char *hex_start = NULL;
    const dani_msg_desc_t *m;
    r.p = line;
    r.end = line + len;
    r.err = err;
    r.errsize = errsize;
    r.failed = 0;
    cmd->has_seq = 0;
    cmd->raw_len = 0;
    skip_ws(&r);
    if (r.p >= r.end) {
        return 0;
    }
    if (expect_char(&r, '{') < 0) {
        return -1;
    }
    skip_ws(&r);
    if (r.p < r.end && *r.p == '}') {
        r.p++;
    } else {
        for (;;) {
            if (read_string(&r, key, sizeof key) < 0) {
                /* an unusually long key: not one we know, skip it */
                return -1;
            }
            if (expect_char(&r, ':') < 0) {
                return -1;
            }
            if (strcmp(key, "kind") == 0) {
                if (peek_value(&r) != V_STRING || read_string(&r, kind, sizeof kind) < 0) {
                    return fail(&r, "kind must be 'frame' or 'raw'");
                }
            } else if (strcmp(key, "msg") == 0) {
                if (peek_value(&r) != V_STRING || read_string(&r, msg, sizeof msg) < 0) {
                    return fail(&r, "unknown message name");
                }
                have_msg = 1;
            } else if (strcmp(key, "seq") == 0) {
                if (peek_value(&r) != V_INT || read_int(&r, &seq) < 0) {
                    return fail(&r, "seq must be an int in 0..255");
                }
                cmd->has_seq = 1;
            } else if (strcmp(key, "fields") == 0) {
                if (read_fields(&r, vals, &nvals) < 0) {
                    return -1;
                }
            } else if (strcmp(key, "hex") == 0) {
                skip_ws(&r);
                hex_start = r.p;
                if (skip_value(&r, 0) < 0) {
                    return -1;
                }
                have_hex = 1;
            } else if (skip_value(&r, 0) < 0) {
                return -1;
            }
            skip_ws(&r);
            if (r.p < r.end && *r.p == ',') {
                r.p++;
                continue;
            }
            if (expect_char(&r, '}') < 0) {
                return -1;
            }
            break;
        }
    }
    skip_ws(&r);
    if (r.p != r.end) {
        return fail(&r, "invalid JSON: extra data after the object");
    }
    if (strcmp(kind, "raw") == 0) {
        /* hex may be long: decode it straight from the line */
        size_t n = 0;
        const char *q = hex_start;
        cmd->kind = DANI_JSON_RAW;
        if (have_hex) {
            if (*q != '"') {
                return fail(&r, "hex must be a string");
            }
            q++;
            while (*q != '"') {
                int hi;
                int lo;
                if (*q == ' ') {
                    q++;
                    continue;
                }
                hi = hex_nibble(q[0]);
                lo = hi < 0 ? -1 : hex_nibble(q[1]);
                if (hi < 0 || lo < 0) {
                    return fail(&r, "hex is not valid hex");
                }
                if (n >= cmd->raw_size) {
                    return fail(&r, "raw line too long");
                }
                cmd->raw[n++] = (uint8_t)((hi << 4) | lo);
                q += 2;
            }
        }
        cmd->raw_len = n;
        return 1;
    }
    if (strcmp(kind, "frame") != 0) {
        return fail(&r, "kind must be 'frame' or 'raw', got '%s'", kind);
    }
    cmd->kind = DANI_JSON_FRAME;
    m = have_msg ? dani_msg_by_name(msg) : NULL;
    if (m == NULL) {
        return fail(&r, "unknown message name '%s'", msg);
    }
    if (cmd->has_seq) {
        if (seq < 0 || seq > 255) {
            return fail(&r, "seq must be an int in 0..255, got %lld", seq);
        }
        cmd->seq = (uint8_t)seq;
    }
    cmd->msg_id = m->id;
    if (build_payload(&r, m, vals, nvals, cmd) < 0) {
        return -1;
    }
    return 1;
}
