/* Tests of the firmware core against a scripted HAL: frames in through the RX ring, frames out
 * of the TX ring decoded by the codec, time stepped to each event as a simulator does.
 * Built three times by the Makefile: as a board (DANI_FW_SIM=0) and as the mock's
 * (DANI_FW_SIM=1) on the host, and as the board on a simulated ATmega2560 (avr/test_shim.c).
 *
 * The frames that come out are checked as they arrive, not logged: 8 KB of RAM holds no log of
 * a 10 s run. The bench keeps, per message id, the count and the last frame; a test that checks
 * a sequence (the sweep's angles) sets a hook that sees each frame as it is decoded. */
#include <stdio.h>
#include <string.h>

#include "dani_fw.h"

#define N_IDS 12 /* slots for the message ids a device sends (11 in the schema) */

typedef struct seen {
    uint8_t msg_id;
    unsigned count;
    dani_frame_t last;
} seen_t;

/* A point in the output: what came out after it (mark_now(), or ALL). */
typedef struct mark {
    unsigned count[N_IDS];
} mark_t;

static const mark_t ALL; /* the mark of setup(): every frame since */

typedef void (*frame_hook_t)(const dani_frame_t *f, uint32_t at);

typedef struct bench {
    uint32_t now;
    int16_t wheel_left, wheel_right;
    unsigned brakes;
    int32_t enc_left, enc_right;
    uint8_t drive;
    int16_t servo;
    unsigned servo_calls;
    unsigned pings;
    uint8_t sonar_async; /* results only on the poll after the ping */
    uint32_t echo_at;
    uint8_t drain; /* empty the TX ring after each poll */
    dani_fw_config_t cfg;
    dani_hal_t hal;
    dani_fw_t fw;
    dani_decoder_t dec;
    seen_t seen[N_IDS];
    unsigned n_seen;
    unsigned n_got;    /* frames decoded since setup() */
    frame_hook_t hook; /* sees each frame and the device time it came out at; reset by setup() */
    uint8_t host_seq;
} bench_t;

static bench_t B;
static unsigned failures;
static unsigned checks;

/* On the AVR the text of each check stays in flash: avr-libc would copy it to RAM. */
#ifdef __AVR__
#include <avr/pgmspace.h>
#define CHECK_FAILED(text)                                                                     \
    printf_P(PSTR("%S:%d: CHECK failed: %S\n"), PSTR(__FILE__), __LINE__, PSTR(text))
#else
#define CHECK_FAILED(text) printf("%s:%d: CHECK failed: %s\n", __FILE__, __LINE__, text)
#endif

#define CHECK(cond)                                                                            \
    do {                                                                                       \
        checks++;                                                                              \
        if (!(cond)) {                                                                         \
            failures++;                                                                        \
            CHECK_FAILED(#cond);                                                               \
        }                                                                                      \
    } while (0)

static uint32_t h_micros(void *u) { return ((bench_t *)u)->now; }
static void h_wheels(void *u, int16_t l, int16_t r)
{
    bench_t *b = u;
    b->wheel_left = l;
    b->wheel_right = r;
    if (l == 0 && r == 0) {
        b->brakes++;
    }
}
static void h_encoders(void *u, int32_t *l, int32_t *r)
{
    *l = ((bench_t *)u)->enc_left;
    *r = ((bench_t *)u)->enc_right;
}
static uint8_t h_drive(void *u) { return ((bench_t *)u)->drive; }
static uint16_t h_battery(void *u) { (void)u; return 12345u; }
static void h_servo(void *u, int16_t a)
{
    ((bench_t *)u)->servo = a;
    ((bench_t *)u)->servo_calls++;
}
static void h_sonar_start(void *u)
{
    bench_t *b = u;
    b->pings++;
    b->echo_at = b->now + (b->sonar_async ? 18000u : 0u);
}
static uint8_t h_sonar_read(void *u, uint16_t *range_mm, uint8_t *status)
{
    bench_t *b = u;
    if ((uint32_t)(b->now - b->echo_at) >= 0x80000000uL) {
        return DANI_HAL_SONAR_PENDING;
    }
    *range_mm = (uint16_t)(1000 + b->servo);
    *status = DANI_SONAR_STATUS_OK;
    return DANI_HAL_SONAR_READY;
}
#if DANI_FW_SIM
static void h_truth(void *u, int32_t *x, int32_t *y, int32_t *yaw)
{
    (void)u;
    *x = 1;
    *y = -2;
    *yaw = 3;
}
#endif

/* The slot of `id`, or N_IDS when it has none (and `add` is 0 or the slots are full). */
static unsigned slot_of(uint8_t id, int add)
{
    unsigned i;
    for (i = 0; i < B.n_seen; i++) {
        if (B.seen[i].msg_id == id) {
            return i;
        }
    }
    if (!add) {
        return N_IDS;
    }
    if (B.n_seen == N_IDS) {
        failures++;
        printf("%s: message id %u: more than %u ids, raise N_IDS\n", __FILE__, (unsigned)id,
               (unsigned)N_IDS);
        return N_IDS;
    }
    B.seen[B.n_seen].msg_id = id;
    return B.n_seen++;
}

static void got(const dani_frame_t *f)
{
    unsigned i = slot_of(f->msg_id, 1);
    if (i < N_IDS) {
        B.seen[i].count++;
        B.seen[i].last = *f;
    }
    B.n_got++;
    if (B.hook != NULL) {
        B.hook(f, B.now);
    }
}

static void drain(void)
{
    uint8_t byte;
    while (dani_fw_tx_pop(&B.fw, &byte)) {
        dani_frame_t f;
        if (dani_decoder_push(&B.dec, byte, &f) == DANI_RX_FRAME) {
            got(&f);
        }
    }
}

static void poll_at(uint32_t t)
{
    B.now = t;
    dani_fw_poll(&B.fw);
    if (B.drain) {
        drain();
    }
}

/* Step through every event before `t` (a simulator's run), then poll at `t`. */
static void run_to(uint32_t t)
{
    for (;;) {
        uint32_t due = dani_fw_next_due_us(&B.fw);
        if (due == t || (uint32_t)(t - due) >= 0x80000000uL) {
            break;
        }
        poll_at(due);
    }
    poll_at(t);
}

static void setup(uint32_t t0)
{
    memset(&B, 0, sizeof B);
    B.now = t0;
    B.drain = 1;
    memcpy(B.cfg.device_name, "bench", 5);
    memcpy(B.cfg.firmware_version, "t-1", 3);
    B.cfg.ticks_per_rev = 1440;
    B.cfg.wheel_radius_left_um = 116000uL;
    B.cfg.wheel_radius_right_um = 116000uL;
    B.cfg.half_wheelbase_um = 177800uL;
    B.cfg.sonar_min_range_mm = 20;
    B.cfg.sonar_max_range_mm = 3000;
    B.cfg.sonar_beam_width_cdeg = 1500;
    B.cfg.servo_limit_min_cdeg = -9000;
    B.cfg.servo_limit_max_cdeg = 9000;
    B.cfg.servo_slew_cdeg_s = 30000;
    B.cfg.min_sample_period_ms = 20;
    B.cfg.sweep_min_cdeg = -9000;
    B.cfg.sweep_max_cdeg = 9000;
    B.cfg.sweep_step_cdeg = 300;
    B.cfg.sample_period_ms = 80;
    B.cfg.failsafe_timeout_ms = 250;
#if DANI_FW_SIM
    B.cfg.rtf_milli = 2000;
    B.cfg.sim_truth = 1;
#endif
    B.hal.user = &B;
    B.hal.micros = h_micros;
    B.hal.set_wheels = h_wheels;
    B.hal.read_encoders = h_encoders;
    B.hal.drive_state = h_drive;
    B.hal.battery_mv = h_battery;
    B.hal.servo_command = h_servo;
    B.hal.sonar_start = h_sonar_start;
    B.hal.sonar_read = h_sonar_read;
#if DANI_FW_SIM
    B.hal.truth_pose = h_truth;
#endif
    dani_decoder_init(&B.dec);
    dani_fw_init(&B.fw, &B.cfg, &B.hal);
}

static void host_send(uint8_t id, const uint8_t *payload, uint8_t len)
{
    uint8_t wire[DANI_MAX_WIRE];
    size_t n = 0;
    size_t i;
    CHECK(dani_encode(id, B.host_seq++, payload, len, wire, sizeof wire, &n) == DANI_OK);
    for (i = 0; i < n; i++) {
        CHECK(dani_fw_rx_push(&B.fw, wire[i]));
    }
    poll_at(B.now);
}

static void send_empty(uint8_t id) { host_send(id, NULL, 0); }

static void send_motor(int16_t l, int16_t r)
{
    uint8_t p[DANI_MSG_MOTOR_CMD_LEN];
    dani_motor_cmd_t m;
    m.left_mrad_s = l;
    m.right_mrad_s = r;
    dani_motor_cmd_pack(&m, p);
    host_send(DANI_MSG_MOTOR_CMD_ID, p, sizeof p);
}

static void send_param_set(uint16_t id, int32_t value)
{
    uint8_t p[DANI_MSG_PARAM_SET_LEN];
    dani_param_set_t m;
    m.param_id = id;
    m.value = value;
    dani_param_set_pack(&m, p);
    host_send(DANI_MSG_PARAM_SET_ID, p, sizeof p);
}

static void send_sweep(int16_t lo, int16_t hi, uint16_t step, uint16_t period_ms)
{
    uint8_t p[DANI_MSG_SWEEP_CONFIG_LEN];
    dani_sweep_config_t m;
    m.angle_min_cdeg = lo;
    m.angle_max_cdeg = hi;
    m.step_cdeg = step;
    m.sample_period_ms = period_ms;
    dani_sweep_config_pack(&m, p);
    host_send(DANI_MSG_SWEEP_CONFIG_ID, p, sizeof p);
}

static void send_servo(int16_t angle)
{
    uint8_t p[DANI_MSG_SERVO_SET_LEN];
    dani_servo_set_t m;
    m.angle_cdeg = angle;
    dani_servo_set_pack(&m, p);
    host_send(DANI_MSG_SERVO_SET_ID, p, sizeof p);
}

static mark_t mark_now(void)
{
    mark_t m;
    unsigned i;
    memset(&m, 0, sizeof m);
    for (i = 0; i < B.n_seen; i++) {
        m.count[i] = B.seen[i].count;
    }
    return m;
}

/* Frames with `id` since `from`. */
static unsigned count(uint8_t id, const mark_t *from)
{
    unsigned i = slot_of(id, 0);
    return i < N_IDS ? B.seen[i].count - from->count[i] : 0u;
}

/* The last frame with `id` since `from`, or NULL. */
static const dani_frame_t *last(uint8_t id, const mark_t *from)
{
    unsigned i = slot_of(id, 0);
    if (i == N_IDS || B.seen[i].count == from->count[i]) {
        return NULL;
    }
    return &B.seen[i].last;
}

static uint8_t nack_code(const mark_t *from)
{
    const dani_frame_t *f = last(DANI_MSG_NACK_ID, from);
    dani_nack_t m;
    if (f == NULL) {
        return 0;
    }
    dani_nack_unpack(f->payload, &m);
    return m.error_code;
}

static uint16_t last_flags(void)
{
    dani_status_t s;
    const dani_frame_t *f = last(DANI_MSG_STATUS_ID, &ALL);
    if (f == NULL) {
        return 0xFFFFu;
    }
    dani_status_unpack(f->payload, &s);
    return s.flags;
}

static void test_hello(void)
{
    dani_hello_ack_t m;
    const dani_frame_t *f;
    setup(1000u);
    send_empty(DANI_MSG_HELLO_ID); /* an empty HELLO reads as zeros: answered all the same */
    f = last(DANI_MSG_HELLO_ACK_ID, &ALL);
    CHECK(f != NULL);
    if (f == NULL) {
        return;
    }
    dani_hello_ack_unpack(f->payload, &m);
    CHECK(m.protocol_version == DANI_PROTOCOL_VERSION);
    CHECK(m.schema_hash == DANI_SCHEMA_HASH);
    CHECK(memcmp(m.device_name, "bench\0", 6) == 0);
    CHECK(m.ticks_per_rev == 1440 && m.half_wheelbase_um == 177800uL);
    CHECK(m.max_payload == DANI_MAX_PAYLOAD);
#if DANI_FW_SIM
    CHECK(m.capabilities == 0x0Fu && m.rtf_milli == 2000uL);
#else
    CHECK(m.capabilities == 0x0Eu && m.rtf_milli == 1000uL);
#endif
}

static void test_rates(uint32_t t0)
{
    setup(t0);
    run_to(t0 + 10000000uL);
    CHECK(count(DANI_MSG_ENCODERS_ID, &ALL) == 500);
    CHECK(count(DANI_MSG_STATUS_ID, &ALL) == 100);
    CHECK(count(DANI_MSG_HEARTBEAT_ID, &ALL) == 10);
    CHECK(count(DANI_MSG_SONAR_ID, &ALL) == 125);
#if DANI_FW_SIM
    CHECK(count(DANI_MSG_TRUTH_POSE_ID, &ALL) == 500);
#else
    CHECK(count(DANI_MSG_TRUTH_POSE_ID, &ALL) == 0);
#endif
    CHECK(B.fw.tx_dropped == 0);
}

static void test_motor_refused_and_clamped(void)
{
    mark_t mark;
    setup(0);
    send_motor(100, 100);
    CHECK(nack_code(&ALL) == DANI_ERROR_CODE_NOT_ARMED);
    mark = mark_now();
    run_to(100000uL);
    send_motor(100, 100); /* within 200 ms of the last NACK: silent */
    CHECK(count(DANI_MSG_NACK_ID, &mark) == 0);
    run_to(200000uL);
    send_motor(100, 100);
    CHECK(count(DANI_MSG_NACK_ID, &mark) == 1);
    CHECK(B.wheel_left == 0 && B.wheel_right == 0);
    send_empty(DANI_MSG_ARM_ID);
    CHECK(last(DANI_MSG_ACK_ID, &ALL) != NULL);
    send_param_set(DANI_PARAM_MAX_WHEEL_SPEED_MRAD_S, 5000);
    send_motor(9000, -32768);
    CHECK(B.wheel_left == 5000 && B.wheel_right == -5000);
    send_motor(0, 0);
    CHECK(B.brakes >= 2); /* init and the zero command */
}

static void test_failsafe(void)
{
    mark_t mark;
    setup(5000u);
    send_empty(DANI_MSG_ARM_ID);
    send_motor(1000, 1000);
    CHECK(B.wheel_left == 1000);
    run_to(5000u + 249999uL);
    CHECK(B.wheel_left == 1000 && (B.fw.state & DANI_FW_ARMED));
    run_to(5000u + 250000uL);
    CHECK(B.wheel_left == 0 && !(B.fw.state & DANI_FW_ARMED));
    CHECK(last(DANI_MSG_LOG_ID, &ALL) != NULL &&
          memcmp(last(DANI_MSG_LOG_ID, &ALL)->payload + 1,
                 "failsafe: no command for 250 ms, motors off", 44) == 0);
    run_to(400000uL);
    CHECK(last_flags() & DANI_STATUS_FLAG_FAILSAFE);
    mark = mark_now();
    send_motor(1000, 1000);
    CHECK(nack_code(&mark) == DANI_ERROR_CODE_FAILSAFE_LATCHED && B.wheel_left == 0);
    /* a HEARTBEAT feeds the timer as a MOTOR_CMD does; a new timeout counts from now */
    send_empty(DANI_MSG_ARM_ID);
    send_param_set(DANI_PARAM_FAILSAFE_TIMEOUT_MS, 100);
    run_to(480000uL);
    {
        uint8_t hb[DANI_MSG_HEARTBEAT_LEN];
        memset(hb, 0, sizeof hb);
        host_send(DANI_MSG_HEARTBEAT_ID, hb, sizeof hb);
    }
    run_to(579999uL);
    CHECK(B.fw.state & DANI_FW_ARMED);
    run_to(580000uL);
    CHECK(!(B.fw.state & DANI_FW_ARMED) && (B.fw.state & DANI_FW_FAILSAFE));
}

static void test_estop(void)
{
    mark_t mark;
    setup(0);
    send_empty(DANI_MSG_ARM_ID);
    send_motor(500, 500);
    send_empty(DANI_MSG_ESTOP_ID);
    CHECK(B.wheel_left == 0 && (B.fw.state & DANI_FW_ESTOP));
    run_to(1000000uL); /* latched: no failsafe while disarmed */
    CHECK(last(DANI_MSG_LOG_ID, &ALL) == NULL);
    CHECK((last_flags() & (DANI_STATUS_FLAG_ESTOP | DANI_STATUS_FLAG_ARMED)) == DANI_STATUS_FLAG_ESTOP);
    mark = mark_now();
    send_motor(500, 500);
    CHECK(nack_code(&mark) == DANI_ERROR_CODE_ESTOP_LATCHED && B.wheel_left == 0);
    send_empty(DANI_MSG_ARM_ID);
    send_motor(500, 500);
    CHECK(B.wheel_left == 500);
    send_empty(DANI_MSG_STOP_ID);
    CHECK(B.wheel_left == 0 && (B.fw.state & DANI_FW_ARMED));
}

static void test_params(void)
{
    mark_t mark;
    uint8_t p[2] = {99, 0};
    dani_param_value_t v;
    setup(0);
    host_send(DANI_MSG_PARAM_GET_ID, p, 2);
    CHECK(nack_code(&ALL) == DANI_ERROR_CODE_UNKNOWN_PARAM);
    mark = mark_now();
    send_param_set(DANI_PARAM_FAILSAFE_TIMEOUT_MS, 19);
    CHECK(nack_code(&mark) == DANI_ERROR_CODE_BAD_VALUE);
    mark = mark_now();
    send_param_set(DANI_PARAM_ENCODER_RATE_HZ, 100);
    CHECK(last(DANI_MSG_PARAM_VALUE_ID, &mark) != NULL);
    dani_param_value_unpack(last(DANI_MSG_PARAM_VALUE_ID, &mark)->payload, &v);
    CHECK(v.param_id == DANI_PARAM_ENCODER_RATE_HZ && v.value == 100);
    mark = mark_now();
    run_to(1000000uL);
    CHECK(count(DANI_MSG_ENCODERS_ID, &mark) == 100);
    p[0] = DANI_PARAM_TRUTH_RATE_HZ;
    mark = mark_now();
    host_send(DANI_MSG_PARAM_GET_ID, p, 2);
#if DANI_FW_SIM
    CHECK(last(DANI_MSG_PARAM_VALUE_ID, &mark) != NULL);
    mark = mark_now();
    send_param_set(DANI_PARAM_TRUTH_RATE_HZ, 0);
    run_to(2000000uL);
    CHECK(count(DANI_MSG_TRUTH_POSE_ID, &mark) == 0);
#else
    CHECK(nack_code(&mark) == DANI_ERROR_CODE_UNKNOWN_PARAM);
#endif
}

static void test_time_sync_and_unknown(void)
{
    uint8_t p[DANI_MSG_TIME_SYNC_REQUEST_LEN];
    dani_time_sync_request_t req;
    dani_time_sync_response_t m;
    setup(0xFFFFFFF0uL);
    req.t1_host_us = 0xDEADBEEFuL;
    dani_time_sync_request_pack(&req, p);
    host_send(DANI_MSG_TIME_SYNC_REQUEST_ID, p, sizeof p);
    CHECK(last(DANI_MSG_TIME_SYNC_RESPONSE_ID, &ALL) != NULL);
    dani_time_sync_response_unpack(last(DANI_MSG_TIME_SYNC_RESPONSE_ID, &ALL)->payload, &m);
    CHECK(m.t1_host_us == 0xDEADBEEFuL && m.t2_device_us == 0xFFFFFFF0uL && m.t3_device_us == 4u);
    send_empty(DANI_MSG_ACK_ID); /* a device-to-host message */
    CHECK(nack_code(&ALL) == DANI_ERROR_CODE_UNKNOWN_MESSAGE);
}

static int16_t sonar_angle(const dani_frame_t *f)
{
    dani_sonar_t s;
    dani_sonar_unpack(f->payload, &s);
    return s.servo_angle_cdeg;
}

/* What the sweep test's hooks check of the SONAR frames as they come out. */
static struct {
    int16_t expect; /* the angle of the next reading */
    int dir;
    unsigned n; /* readings seen */
    uint32_t first_at; /* device time of the first */
} W;

static const int16_t sweep_order[] = {-1000, 0, 1000, 1500, 500, -500, -1000, 0};

/* Back and forth from -90 to 90 by 3 degrees. */
static void hook_sweep(const dani_frame_t *f, uint32_t at)
{
    (void)at;
    if (f->msg_id != DANI_MSG_SONAR_ID) {
        return;
    }
    CHECK(sonar_angle(f) == W.expect);
    if (W.expect == 9000) {
        W.dir = -1;
    }
    W.expect = (int16_t)(W.expect + W.dir * 300);
}

/* Held at -90. */
static void hook_hold(const dani_frame_t *f, uint32_t at)
{
    if (f->msg_id != DANI_MSG_SONAR_ID) {
        return;
    }
    CHECK(sonar_angle(f) == -9000);
    if (W.n++ == 0) {
        W.first_at = at;
    }
}

/* The first readings of a narrower sweep, in sweep_order. */
static void hook_order(const dani_frame_t *f, uint32_t at)
{
    (void)at;
    if (f->msg_id != DANI_MSG_SONAR_ID || W.n >= 8u) {
        return;
    }
    CHECK(sonar_angle(f) == sweep_order[W.n]);
    W.n++;
}

static void test_sweep(void)
{
    mark_t mark;
    setup(0);
    W.expect = -9000;
    W.dir = 1;
    B.hook = hook_sweep;
    run_to(61u * 80000uL); /* one ping per 80 ms: -90 .. 90 by 3, then back */
    B.hook = NULL;
    CHECK(count(DANI_MSG_SONAR_ID, &ALL) == 61);
    /* hold at -90 from +90: the next ping waits for the servo to get there */
    send_servo(-9000);
    CHECK(last(DANI_MSG_ACK_ID, &ALL) != NULL && B.servo == -9000);
    {
        uint32_t t = B.now;
        uint32_t travel = B.fw.servo_travel_us;
        W.n = 0;
        B.hook = hook_hold;
        run_to(t + 3000000uL);
        B.hook = NULL;
        CHECK(travel > 80000uL);
        CHECK(W.n > 0u && W.first_at == t + travel);
    }
    mark = mark_now();
    send_sweep(-3000, 3000, 0, 80); /* step 0 */
    CHECK(nack_code(&mark) == DANI_ERROR_CODE_BAD_VALUE);
    mark = mark_now();
    send_sweep(-3000, 3000, 1000, 19); /* faster than the PING))) */
    CHECK(nack_code(&mark) == DANI_ERROR_CODE_BAD_VALUE);
    mark = mark_now();
    send_sweep(-9100, 3000, 1000, 50);
    CHECK(nack_code(&mark) == DANI_ERROR_CODE_BAD_VALUE);
    mark = mark_now();
    send_servo(-9001);
    CHECK(nack_code(&mark) == DANI_ERROR_CODE_BAD_VALUE);
    mark = mark_now();
    W.n = 0;
    B.hook = hook_order;
    send_sweep(-1000, 1500, 1000, 50);
    CHECK(last(DANI_MSG_ACK_ID, &mark) != NULL);
    run_to(B.now + 2000000uL);
    B.hook = NULL;
    CHECK(W.n == 8u);
}

static void test_async_sonar(void)
{
    dani_sonar_t s;
    setup(0);
    B.sonar_async = 1;
    run_to(80000uL);
    CHECK(count(DANI_MSG_SONAR_ID, &ALL) == 0 && B.pings == 1);
    CHECK(dani_fw_next_due_us(&B.fw) == 80000uL); /* waiting for the echo: poll again */
    poll_at(98000uL);
    CHECK(count(DANI_MSG_SONAR_ID, &ALL) == 1);
    dani_sonar_unpack(last(DANI_MSG_SONAR_ID, &ALL)->payload, &s);
    CHECK(s.device_time_us == 80000uL && s.servo_angle_cdeg == -9000 && B.servo == -8700);
}

static void test_collision_and_watchdog(void)
{
    setup(0);
    run_to(150000uL);
    B.drive = DANI_HAL_CONTACT | DANI_HAL_MOVING;
    dani_fw_note_watchdog(&B.fw);
    run_to(250000uL);
    CHECK(count(DANI_MSG_LOG_ID, &ALL) == 1);
    CHECK((last_flags() & (DANI_STATUS_FLAG_COLLISION | DANI_STATUS_FLAG_MOVING |
                           DANI_STATUS_FLAG_WATCHDOG)) == 0x2Cu);
    run_to(350000uL);
    CHECK(count(DANI_MSG_LOG_ID, &ALL) == 1); /* once per contact */
    CHECK(!(last_flags() & DANI_STATUS_FLAG_WATCHDOG));
}

static void test_rings(void)
{
    unsigned i;
    unsigned pushed = 0;
    uint8_t bulk[300];
    uint8_t out[8];
    setup(0);
    memset(bulk, 0x55, sizeof bulk);
    /* the bulk forms: what does not fit stays with the caller, nothing counts as lost */
    CHECK(dani_fw_rx_put(&B.fw, bulk, sizeof bulk) == DANI_FW_RX_RING_SIZE - 1u);
    CHECK(B.fw.rx_overruns == 0 && dani_fw_rx_room(&B.fw) == 0);
    B.drain = 0;
    poll_at(0);
    CHECK(dani_fw_rx_push(&B.fw, 0)); /* ends the oversize run the 0x55 bytes made */
    send_empty(DANI_MSG_HELLO_ID);
    CHECK(dani_fw_tx_take(&B.fw, out, sizeof out) == sizeof out && out[sizeof out - 1] != 0);
    CHECK(dani_fw_tx_pending(&B.fw) == DANI_WIRE_SIZE(DANI_MSG_HELLO_ACK_LEN) - sizeof out);
    setup(0);
    for (i = 0; i < 2u * DANI_FW_RX_RING_SIZE; i++) {
        pushed += dani_fw_rx_push(&B.fw, 0x55u);
    }
    CHECK(pushed == DANI_FW_RX_RING_SIZE - 1u && B.fw.rx_overruns == DANI_FW_RX_RING_SIZE + 1u);
    CHECK(dani_fw_rx_room(&B.fw) == 0);
    poll_at(0);
    CHECK(dani_fw_rx_room(&B.fw) == DANI_FW_RX_RING_SIZE - 1u);
    B.drain = 0; /* nobody sends: whole frames are dropped, never parts of them */
    run_to(2000000uL);
    CHECK(B.fw.tx_dropped > 0 && dani_fw_tx_pending(&B.fw) <= DANI_FW_TX_RING_SIZE - 1u);
    drain();
    B.drain = 1;
    run_to(2100000uL);
    /* the host sees the loss as one sequence gap, and no bad frame */
    CHECK(B.dec.bad_total == 0 && B.dec.seq_gaps == 1 && B.n_got > 12u);
}

int main(int argc, char **argv)
{
    (void)argc;
    (void)argv;
    test_hello();
    test_rates(12500000uL);
    test_rates(0xFFFFFFFFuL - 3000000uL); /* across the clock's wrap */
    test_motor_refused_and_clamped();
    test_failsafe();
    test_estop();
    test_params();
    test_time_sync_and_unknown();
    test_sweep();
    test_async_sonar();
    test_collision_and_watchdog();
    test_rings();
    printf("test_dani_fw (DANI_FW_SIM=%d, context %u bytes): %u checks, %u failures\n", DANI_FW_SIM,
           (unsigned)sizeof(dani_fw_t), checks, failures);
    return failures != 0u;
}
