/* dani-hil reference firmware core; see dani_fw.h. C99, no malloc, no globals, no stdio, no
 * floating point. Every time is a u32 of device microseconds compared modulo 2^32; every
 * product is taken in 32 bits with its bound noted, so a 16-bit int changes nothing. */
#include "dani_fw.h"

#include <string.h>

#define RX_MASK ((uint8_t)(DANI_FW_RX_RING_SIZE - 1u))
#define TX_MASK ((uint8_t)(DANI_FW_TX_RING_SIZE - 1u))

/* t is at or before now (modulo 2^32: within half the clock's range behind). */
static uint8_t reached(uint32_t t, uint32_t now)
{
    return (uint32_t)(now - t) < 0x80000000uL;
}

/* -- parameters ---------------------------------------------------------------------------- */

typedef struct param_spec {
    int32_t def;
    int32_t min;
    int32_t max;
} param_spec_t;

static const param_spec_t PARAMS[DANI_FW_PARAM_COUNT] = {
    {DANI_PARAM_FAILSAFE_TIMEOUT_MS_DEFAULT, DANI_PARAM_FAILSAFE_TIMEOUT_MS_MIN,
     DANI_PARAM_FAILSAFE_TIMEOUT_MS_MAX},
    {DANI_PARAM_ENCODER_RATE_HZ_DEFAULT, DANI_PARAM_ENCODER_RATE_HZ_MIN,
     DANI_PARAM_ENCODER_RATE_HZ_MAX},
    {DANI_PARAM_STATUS_RATE_HZ_DEFAULT, DANI_PARAM_STATUS_RATE_HZ_MIN,
     DANI_PARAM_STATUS_RATE_HZ_MAX},
    {DANI_PARAM_TRUTH_RATE_HZ_DEFAULT, DANI_PARAM_TRUTH_RATE_HZ_MIN, DANI_PARAM_TRUTH_RATE_HZ_MAX},
    {DANI_PARAM_MAX_WHEEL_SPEED_MRAD_S_DEFAULT, DANI_PARAM_MAX_WHEEL_SPEED_MRAD_S_MIN,
     DANI_PARAM_MAX_WHEEL_SPEED_MRAD_S_MAX},
    {DANI_PARAM_SONAR_NOISE_ENABLED_DEFAULT, DANI_PARAM_SONAR_NOISE_ENABLED_MIN,
     DANI_PARAM_SONAR_NOISE_ENABLED_MAX},
};

/* Parameters a board build does not have: the true pose's rate and the simulated noise. */
static uint8_t param_known(uint16_t id)
{
    if (id < 1u || id > DANI_FW_PARAM_COUNT) {
        return 0;
    }
#if !DANI_FW_SIM
    if (id == DANI_PARAM_TRUTH_RATE_HZ || id == DANI_PARAM_SONAR_NOISE_ENABLED) {
        return 0;
    }
#endif
    return 1;
}

int32_t dani_fw_param(const dani_fw_t *fw, uint16_t id)
{
    return param_known(id) ? fw->params[id - 1u] : 0;
}

/* The period of a rate task in microseconds; 0 when its rate is 0 (off). */
static uint32_t task_period_us(const dani_fw_t *fw, uint8_t task)
{
    int32_t rate;
    switch (task) {
    case DANI_FW_TASK_ENCODERS: rate = fw->params[DANI_PARAM_ENCODER_RATE_HZ - 1u]; break;
    case DANI_FW_TASK_STATUS: rate = fw->params[DANI_PARAM_STATUS_RATE_HZ - 1u]; break;
    case DANI_FW_TASK_TRUTH: rate = fw->params[DANI_PARAM_TRUTH_RATE_HZ - 1u]; break;
    case DANI_FW_TASK_SONAR: return (uint32_t)fw->sample_period_ms * 1000uL;
    default: return DANI_FW_HEARTBEAT_PERIOD_US;
    }
    return rate > 0 ? 1000000uL / (uint32_t)rate : 0u;
}

static void schedule(dani_fw_t *fw, uint8_t task, uint32_t from_us)
{
    uint32_t period = task_period_us(fw, task);
    uint8_t bit = (uint8_t)(1u << task);
#if DANI_FW_SIM
    if (task == DANI_FW_TASK_TRUTH && !fw->cfg->sim_truth) {
        period = 0;
    }
#else
    if (task == DANI_FW_TASK_TRUTH) {
        period = 0;
    }
#endif
    if (period == 0u) {
        fw->task_on = (uint8_t)(fw->task_on & ~bit);
        return;
    }
    fw->task_on = (uint8_t)(fw->task_on | bit);
    fw->next_us[task] = from_us + period;
}

/* -- rings and sending --------------------------------------------------------------------- */

uint8_t dani_fw_rx_push(dani_fw_t *fw, uint8_t byte)
{
    uint8_t head = fw->rx_head;
    uint8_t next = (uint8_t)((head + 1u) & RX_MASK);
    if (next == fw->rx_tail) {
        fw->rx_overruns++;
        return 0;
    }
    fw->rx_ring[head] = byte;
    fw->rx_head = next; /* publish after the byte is stored */
    return 1;
}

uint8_t dani_fw_tx_pop(dani_fw_t *fw, uint8_t *byte)
{
    uint8_t tail = fw->tx_tail;
    if (tail == fw->tx_head) {
        return 0;
    }
    *byte = fw->tx_ring[tail];
    fw->tx_tail = (uint8_t)((tail + 1u) & TX_MASK);
    return 1;
}

uint16_t dani_fw_rx_put(dani_fw_t *fw, const uint8_t *data, uint16_t len)
{
    uint16_t n = 0;
    uint8_t head = fw->rx_head;
    while (n < len) {
        uint8_t next = (uint8_t)((head + 1u) & RX_MASK);
        if (next == fw->rx_tail) {
            break; /* full: the rest stays with the caller */
        }
        fw->rx_ring[head] = data[n++];
        head = next;
    }
    fw->rx_head = head; /* publish after the bytes are stored */
    return n;
}

uint16_t dani_fw_tx_take(dani_fw_t *fw, uint8_t *out, uint16_t max)
{
    uint16_t n = 0;
    while (n < max && dani_fw_tx_pop(fw, &out[n])) {
        n++;
    }
    return n;
}

uint16_t dani_fw_tx_pending(const dani_fw_t *fw)
{
    return (uint16_t)((uint8_t)(fw->tx_head - fw->tx_tail) & TX_MASK);
}

uint16_t dani_fw_rx_room(const dani_fw_t *fw)
{
    uint16_t used = (uint16_t)((uint8_t)(fw->rx_head - fw->rx_tail) & RX_MASK);
    return (uint16_t)(DANI_FW_RX_RING_SIZE - 1u - used);
}

/* Frame one message into the TX ring; a frame that does not fit whole is dropped (counted).
 * The sequence number advances either way, so the host sees the loss as a gap. */
static void send(dani_fw_t *fw, uint8_t msg_id, const uint8_t *payload, uint8_t len)
{
    uint8_t wire[DANI_MAX_WIRE];
    size_t n = 0;
    size_t i;
    uint16_t room;
    uint8_t head;
    uint8_t was_empty;
    if (dani_encode(msg_id, fw->tx_seq, payload, len, wire, sizeof wire, &n) != DANI_OK) {
        return; /* not reached: every message here is in the schema and fits */
    }
    fw->tx_seq = (uint8_t)(fw->tx_seq + 1u);
    room = (uint16_t)(DANI_FW_TX_RING_SIZE - 1u - dani_fw_tx_pending(fw));
    if (n > room) {
        fw->tx_dropped++;
        return;
    }
    head = fw->tx_head;
    was_empty = (uint8_t)(head == fw->tx_tail);
    for (i = 0; i < n; i++) {
        fw->tx_ring[head] = wire[i];
        head = (uint8_t)((head + 1u) & TX_MASK);
    }
    fw->tx_head = head; /* publish the whole frame at once */
    fw->tx_frames++;
    if (was_empty && fw->hal->tx_ready != NULL) {
        fw->hal->tx_ready(fw->hal->user);
    }
}

static void send_ack(dani_fw_t *fw, const dani_frame_t *cmd)
{
    uint8_t p[DANI_MSG_ACK_LEN];
    dani_ack_t m;
    m.ref_seq = cmd->seq;
    m.ref_msg_id = cmd->msg_id;
    dani_ack_pack(&m, p);
    send(fw, DANI_MSG_ACK_ID, p, sizeof p);
}

static void send_nack(dani_fw_t *fw, const dani_frame_t *cmd, uint8_t code)
{
    uint8_t p[DANI_MSG_NACK_LEN];
    dani_nack_t m;
    m.ref_seq = cmd->seq;
    m.ref_msg_id = cmd->msg_id;
    m.error_code = code;
    dani_nack_pack(&m, p);
    send(fw, DANI_MSG_NACK_ID, p, sizeof p);
}

static void send_param_value(dani_fw_t *fw, uint16_t id)
{
    uint8_t p[DANI_MSG_PARAM_VALUE_LEN];
    dani_param_value_t m;
    m.param_id = id;
    m.value = fw->params[id - 1u];
    dani_param_value_pack(&m, p);
    send(fw, DANI_MSG_PARAM_VALUE_ID, p, sizeof p);
}

/* LOG(WARNING, a ## number ## b): the text is built without stdio. */
static void send_log(dani_fw_t *fw, const char *a, int32_t number, const char *b)
{
    uint8_t p[DANI_MSG_LOG_LEN];
    char digits[11];
    uint8_t n = 1; /* p[0] is the severity */
    uint8_t k = 0;
    uint32_t v;
    memset(p, 0, sizeof p);
    p[0] = (uint8_t)DANI_LOG_SEVERITY_WARNING;
    while (*a != '\0' && n < sizeof p) {
        p[n++] = (uint8_t)*a++;
    }
    if (number >= 0) {
        v = (uint32_t)number;
        do {
            digits[k++] = (char)('0' + (char)(v % 10u));
            v /= 10u;
        } while (v != 0u && k < sizeof digits);
        while (k > 0u && n < sizeof p) {
            p[n++] = (uint8_t)digits[--k];
        }
    }
    while (b != NULL && *b != '\0' && n < sizeof p) {
        p[n++] = (uint8_t)*b++;
    }
    send(fw, DANI_MSG_LOG_ID, p, sizeof p);
}

/* -- state --------------------------------------------------------------------------------- */

uint16_t dani_fw_flags(const dani_fw_t *fw)
{
    uint16_t f = 0;
    uint8_t drive = fw->hal->drive_state(fw->hal->user);
    if (fw->state & DANI_FW_FAILSAFE) {
        f |= DANI_STATUS_FLAG_FAILSAFE;
    }
    if (fw->state & DANI_FW_ESTOP) {
        f |= DANI_STATUS_FLAG_ESTOP;
    }
    if (drive & DANI_HAL_CONTACT) {
        f |= DANI_STATUS_FLAG_COLLISION;
    }
    if (fw->state & DANI_FW_WATCHDOG) {
        f |= DANI_STATUS_FLAG_WATCHDOG;
    }
    if (fw->state & DANI_FW_ARMED) {
        f |= DANI_STATUS_FLAG_ARMED;
    }
    if (drive & DANI_HAL_MOVING) {
        f |= DANI_STATUS_FLAG_MOVING;
    }
    return f;
}

void dani_fw_note_watchdog(dani_fw_t *fw)
{
    fw->state |= DANI_FW_WATCHDOG;
}

static void brake(dani_fw_t *fw)
{
    fw->hal->set_wheels(fw->hal->user, 0, 0);
}

/* -- servo and sweep ----------------------------------------------------------------------- */

/* Where the servo is now, from the firmware's own model of it: it left servo_from_cdeg at
 * servo_move_us toward servo_target_cdeg at the slew rate. (elapsed/100)*slew stays below
 * |span|*10^4 < 7*10^8 while the move lasts. */
static int16_t servo_angle(const dani_fw_t *fw, uint32_t now)
{
    uint32_t elapsed = now - fw->servo_move_us;
    uint32_t moved;
    if (elapsed >= fw->servo_travel_us) {
        return fw->servo_target_cdeg;
    }
    moved = (elapsed / 100u) * fw->cfg->servo_slew_cdeg_s / 10000u;
    if (fw->servo_target_cdeg >= fw->servo_from_cdeg) {
        return (int16_t)(fw->servo_from_cdeg + (int32_t)moved);
    }
    return (int16_t)(fw->servo_from_cdeg - (int32_t)moved);
}

static void servo_to(dani_fw_t *fw, int16_t angle_cdeg, uint32_t now)
{
    int16_t at = servo_angle(fw, now);
    int32_t span = (int32_t)angle_cdeg - at;
    uint32_t dist = (uint32_t)(span < 0 ? -span : span); /* < 65536 */
    fw->servo_from_cdeg = at;
    fw->servo_target_cdeg = angle_cdeg;
    fw->servo_move_us = now;
    fw->servo_travel_us =
        (uint32_t)(fw->cfg->servo_slew_cdeg_s ? dist * 10000uL / fw->cfg->servo_slew_cdeg_s * 100uL
                                              : 0u);
    fw->hal->servo_command(fw->hal->user, angle_cdeg);
}

/* After a reading: one step along the sweep, turning round at its ends. */
static void sweep_step(dani_fw_t *fw, uint32_t now)
{
    int32_t lo = fw->sweep_min_cdeg;
    int32_t hi = fw->sweep_max_cdeg;
    int32_t target = fw->servo_target_cdeg;
    int32_t next;
    if (!(fw->state & DANI_FW_SWEEPING) || hi <= lo) {
        return;
    }
    next = target + (int32_t)fw->sweep_dir * (int32_t)fw->sweep_step_cdeg;
    if (next > hi || next < lo) {
        if ((fw->sweep_dir > 0 && target >= hi) || (fw->sweep_dir < 0 && target <= lo)) {
            fw->sweep_dir = (int8_t)-fw->sweep_dir;
            next = target + (int32_t)fw->sweep_dir * (int32_t)fw->sweep_step_cdeg;
        }
        next = next < lo ? lo : (next > hi ? hi : next);
    }
    servo_to(fw, (int16_t)next, now);
}

/* The next ping waits for the servo to settle, and at least one sample period. */
static void reschedule_sonar(dani_fw_t *fw, uint32_t now)
{
    uint32_t wait = (uint32_t)fw->sample_period_ms * 1000uL;
    if (fw->servo_travel_us > wait) {
        wait = fw->servo_travel_us;
    }
    fw->next_us[DANI_FW_TASK_SONAR] = now + wait;
}

static void sonar_collect(dani_fw_t *fw, uint32_t now)
{
    uint8_t p[DANI_MSG_SONAR_LEN];
    dani_sonar_t m;
    uint16_t range_mm = 0;
    uint8_t status = 0;
    if (!(fw->state & DANI_FW_PINGING) ||
        fw->hal->sonar_read(fw->hal->user, &range_mm, &status) != DANI_HAL_SONAR_READY) {
        return;
    }
    fw->state = (uint8_t)(fw->state & ~DANI_FW_PINGING);
    m.device_time_us = fw->ping_us;
    m.servo_angle_cdeg = fw->ping_angle_cdeg;
    m.range_mm = range_mm;
    m.status = status;
    dani_sonar_pack(&m, p);
    send(fw, DANI_MSG_SONAR_ID, p, sizeof p);
    sweep_step(fw, now);
}

/* -- periodic tasks ------------------------------------------------------------------------ */

static void task_encoders(dani_fw_t *fw, uint32_t now)
{
    uint8_t p[DANI_MSG_ENCODERS_LEN];
    dani_encoders_t m;
    m.device_time_us = now;
    fw->hal->read_encoders(fw->hal->user, &m.left_ticks, &m.right_ticks);
    dani_encoders_pack(&m, p);
    send(fw, DANI_MSG_ENCODERS_ID, p, sizeof p);
}

static void task_status(dani_fw_t *fw, uint32_t now)
{
    uint8_t p[DANI_MSG_STATUS_LEN];
    dani_status_t m;
    m.device_time_us = now;
    m.battery_mv = fw->hal->battery_mv(fw->hal->user);
    m.flags = dani_fw_flags(fw);
    dani_status_pack(&m, p);
    send(fw, DANI_MSG_STATUS_ID, p, sizeof p);
    fw->state = (uint8_t)(fw->state & ~DANI_FW_WATCHDOG);
}

static void task_heartbeat(dani_fw_t *fw)
{
    uint8_t p[DANI_MSG_HEARTBEAT_LEN];
    dani_heartbeat_t m;
    m.rx_frames = fw->decoder.frames;
    m.rx_bad_frames = fw->decoder.bad_total;
    m.tx_frames = fw->tx_frames;
    m.state_flags = dani_fw_flags(fw);
    dani_heartbeat_pack(&m, p);
    send(fw, DANI_MSG_HEARTBEAT_ID, p, sizeof p);
}

#if DANI_FW_SIM
static void task_truth(dani_fw_t *fw, uint32_t now)
{
    uint8_t p[DANI_MSG_TRUTH_POSE_LEN];
    dani_truth_pose_t m;
    m.device_time_us = now;
    fw->hal->truth_pose(fw->hal->user, &m.x_um, &m.y_um, &m.yaw_urad);
    dani_truth_pose_pack(&m, p);
    send(fw, DANI_MSG_TRUTH_POSE_ID, p, sizeof p);
}
#endif

static void task_sonar(dani_fw_t *fw, uint32_t now)
{
    if (fw->state & DANI_FW_PINGING) {
        return; /* the last echo is not back yet: skip this sample */
    }
    fw->ping_us = now;
    fw->ping_angle_cdeg = fw->servo_target_cdeg;
    fw->state |= DANI_FW_PINGING;
    fw->hal->sonar_start(fw->hal->user);
    sonar_collect(fw, now);
}

static void run_task(dani_fw_t *fw, uint8_t task, uint32_t now)
{
    uint32_t due = fw->next_us[task];
    /* Next run one period after this one was due; a board that fell a whole period behind
     * skips the missed runs instead of sending them in a burst. */
    schedule(fw, task, due);
    if ((fw->task_on & (1u << task)) && reached(fw->next_us[task], now)) {
        schedule(fw, task, now);
    }
    switch (task) {
    case DANI_FW_TASK_ENCODERS: task_encoders(fw, now); break;
#if DANI_FW_SIM
    case DANI_FW_TASK_TRUTH: task_truth(fw, now); break;
#endif
    case DANI_FW_TASK_STATUS: task_status(fw, now); break;
    case DANI_FW_TASK_SONAR: task_sonar(fw, now); break;
    default: task_heartbeat(fw); break;
    }
}

static uint32_t failsafe_deadline(const dani_fw_t *fw)
{
    uint32_t timeout = (uint32_t)fw->params[DANI_PARAM_FAILSAFE_TIMEOUT_MS - 1u] * 1000uL;
    return fw->last_feed_us + timeout;
}

static void trip_failsafe(dani_fw_t *fw)
{
    brake(fw);
    fw->state = (uint8_t)((fw->state & ~DANI_FW_ARMED) | DANI_FW_FAILSAFE);
    send_log(fw, "failsafe: no command for ", fw->params[DANI_PARAM_FAILSAFE_TIMEOUT_MS - 1u],
             " ms, motors off");
}

/* The enabled task due first (ties: the lower task number); DANI_FW_TASKS if none. */
static uint8_t earliest_task(const dani_fw_t *fw, uint32_t now)
{
    uint8_t best = DANI_FW_TASKS;
    uint32_t best_ahead = 0;
    uint8_t k;
    for (k = 0; k < DANI_FW_TASKS; k++) {
        /* distance ahead of now, with overdue tasks (negative) mapped below zero ahead */
        uint32_t ahead = (uint32_t)(fw->next_us[k] - now) ^ 0x80000000uL;
        if (!(fw->task_on & (1u << k))) {
            continue;
        }
        if (best == DANI_FW_TASKS || ahead < best_ahead) {
            best = k;
            best_ahead = ahead;
        }
    }
    return best;
}

static void run_due(dani_fw_t *fw, uint32_t now)
{
    for (;;) {
        uint8_t task = earliest_task(fw, now);
        if (fw->state & DANI_FW_ARMED) {
            uint32_t deadline = failsafe_deadline(fw);
            if (reached(deadline, now) &&
                (task == DANI_FW_TASKS || reached(deadline, fw->next_us[task]))) {
                trip_failsafe(fw);
                continue;
            }
        }
        if (task == DANI_FW_TASKS || !reached(fw->next_us[task], now)) {
            return;
        }
        run_task(fw, task, now);
    }
}

uint32_t dani_fw_next_due_us(const dani_fw_t *fw)
{
    uint32_t now = fw->now_us;
    uint8_t task = earliest_task(fw, now);
    uint32_t due = task == DANI_FW_TASKS ? now + 0x7FFFFFFFuL : fw->next_us[task];
    if (fw->state & DANI_FW_PINGING) {
        return now; /* an echo is awaited: poll again */
    }
    if ((fw->state & DANI_FW_ARMED) && reached(failsafe_deadline(fw), due)) {
        due = failsafe_deadline(fw);
    }
    return reached(due, now) ? now : due;
}

/* -- commands ------------------------------------------------------------------------------ */

static void cmd_hello(dani_fw_t *fw)
{
    const dani_fw_config_t *c = fw->cfg;
    uint8_t p[DANI_MSG_HELLO_ACK_LEN];
    dani_hello_ack_t m;
    m.protocol_version = (uint8_t)DANI_PROTOCOL_VERSION;
    m.schema_hash = DANI_SCHEMA_HASH;
    memcpy(m.device_name, c->device_name, sizeof m.device_name);
    memcpy(m.firmware_version, c->firmware_version, sizeof m.firmware_version);
    m.capabilities = DANI_CAPABILITY_TIME_SYNC | DANI_CAPABILITY_PARAMS | DANI_CAPABILITY_SWEEP;
    m.ticks_per_rev = c->ticks_per_rev;
    m.wheel_radius_left_um = c->wheel_radius_left_um;
    m.wheel_radius_right_um = c->wheel_radius_right_um;
    m.half_wheelbase_um = c->half_wheelbase_um;
    m.sonar_min_range_mm = c->sonar_min_range_mm;
    m.sonar_max_range_mm = c->sonar_max_range_mm;
    m.sonar_beam_width_cdeg = c->sonar_beam_width_cdeg;
    m.max_payload = (uint8_t)DANI_MAX_PAYLOAD;
#if DANI_FW_SIM
    if (c->sim_truth) {
        m.capabilities |= DANI_CAPABILITY_SIM_TRUTH;
    }
    m.rtf_milli = c->rtf_milli;
#else
    m.rtf_milli = 1000u;
#endif
    dani_hello_ack_pack(&m, p);
    send(fw, DANI_MSG_HELLO_ACK_ID, p, sizeof p);
}

static void cmd_motor(dani_fw_t *fw, const dani_frame_t *f, uint32_t now)
{
    dani_motor_cmd_t m;
    uint8_t code = 0;
    int32_t limit = fw->params[DANI_PARAM_MAX_WHEEL_SPEED_MRAD_S - 1u];
    int32_t left;
    int32_t right;
    if (fw->state & DANI_FW_ESTOP) {
        code = DANI_ERROR_CODE_ESTOP_LATCHED;
    } else if (fw->state & DANI_FW_FAILSAFE) {
        code = DANI_ERROR_CODE_FAILSAFE_LATCHED;
    } else if (!(fw->state & DANI_FW_ARMED)) {
        code = DANI_ERROR_CODE_NOT_ARMED;
    }
    if (code != 0u) {
        if (!(fw->state & DANI_FW_NACKED) ||
            (uint32_t)(now - fw->last_nack_us) >= DANI_FW_NACK_MIN_INTERVAL_US) {
            fw->state |= DANI_FW_NACKED;
            fw->last_nack_us = now;
            send_nack(fw, f, code);
        }
        return;
    }
    dani_motor_cmd_unpack(f->payload, &m);
    left = m.left_mrad_s;
    right = m.right_mrad_s;
    left = left > limit ? limit : (left < -limit ? -limit : left);
    right = right > limit ? limit : (right < -limit ? -limit : right);
    fw->hal->set_wheels(fw->hal->user, (int16_t)left, (int16_t)right);
    fw->last_feed_us = now;
}

static void cmd_sweep_config(dani_fw_t *fw, const dani_frame_t *f, uint32_t now)
{
    const dani_fw_config_t *c = fw->cfg;
    dani_sweep_config_t m;
    dani_sweep_config_unpack(f->payload, &m);
    if (!(c->servo_limit_min_cdeg <= m.angle_min_cdeg && m.angle_min_cdeg <= m.angle_max_cdeg &&
          m.angle_max_cdeg <= c->servo_limit_max_cdeg && m.step_cdeg > 0u &&
          c->min_sample_period_ms <= m.sample_period_ms &&
          m.sample_period_ms <= DANI_FW_MAX_SAMPLE_PERIOD_MS)) {
        send_nack(fw, f, DANI_ERROR_CODE_BAD_VALUE);
        return;
    }
    fw->sweep_min_cdeg = m.angle_min_cdeg;
    fw->sweep_max_cdeg = m.angle_max_cdeg;
    fw->sweep_step_cdeg = m.step_cdeg;
    fw->sample_period_ms = m.sample_period_ms;
    fw->sweep_dir = 1;
    fw->state |= DANI_FW_SWEEPING;
    servo_to(fw, m.angle_min_cdeg, now);
    reschedule_sonar(fw, now);
    send_ack(fw, f);
}

static void cmd_servo_set(dani_fw_t *fw, const dani_frame_t *f, uint32_t now)
{
    dani_servo_set_t m;
    dani_servo_set_unpack(f->payload, &m);
    if (m.angle_cdeg < fw->cfg->servo_limit_min_cdeg ||
        m.angle_cdeg > fw->cfg->servo_limit_max_cdeg) {
        send_nack(fw, f, DANI_ERROR_CODE_BAD_VALUE);
        return;
    }
    fw->state = (uint8_t)(fw->state & ~DANI_FW_SWEEPING);
    servo_to(fw, m.angle_cdeg, now);
    reschedule_sonar(fw, now);
    send_ack(fw, f);
}

static void cmd_param_set(dani_fw_t *fw, const dani_frame_t *f, uint32_t now)
{
    dani_param_set_t m;
    const param_spec_t *spec;
    dani_param_set_unpack(f->payload, &m);
    if (!param_known(m.param_id)) {
        send_nack(fw, f, DANI_ERROR_CODE_UNKNOWN_PARAM);
        return;
    }
    spec = &PARAMS[m.param_id - 1u];
    if (m.value < spec->min || m.value > spec->max) {
        send_nack(fw, f, DANI_ERROR_CODE_BAD_VALUE);
        return;
    }
#if DANI_FW_SIM
    if (m.param_id == DANI_PARAM_TRUTH_RATE_HZ && !fw->cfg->sim_truth && m.value != 0) {
        send_nack(fw, f, DANI_ERROR_CODE_BAD_VALUE);
        return;
    }
#endif
    fw->params[m.param_id - 1u] = m.value;
    switch (m.param_id) {
    case DANI_PARAM_ENCODER_RATE_HZ: schedule(fw, DANI_FW_TASK_ENCODERS, now); break;
    case DANI_PARAM_STATUS_RATE_HZ: schedule(fw, DANI_FW_TASK_STATUS, now); break;
    case DANI_PARAM_TRUTH_RATE_HZ: schedule(fw, DANI_FW_TASK_TRUTH, now); break;
    case DANI_PARAM_FAILSAFE_TIMEOUT_MS:
        if (fw->state & DANI_FW_ARMED) {
            fw->last_feed_us = now; /* a new timeout counts from now, not from the past */
        }
        break;
    default: break;
    }
    send_param_value(fw, m.param_id);
}

static void handle(dani_fw_t *fw, const dani_frame_t *f, uint32_t now)
{
    switch (f->msg_id) {
    case DANI_MSG_MOTOR_CMD_ID: cmd_motor(fw, f, now); break;
    case DANI_MSG_HEARTBEAT_ID: fw->last_feed_us = now; break;
    case DANI_MSG_HELLO_ID: cmd_hello(fw); break;
    case DANI_MSG_TIME_SYNC_REQUEST_ID: {
        uint8_t p[DANI_MSG_TIME_SYNC_RESPONSE_LEN];
        dani_time_sync_request_t req;
        dani_time_sync_response_t m;
        dani_time_sync_request_unpack(f->payload, &req);
        m.t1_host_us = req.t1_host_us;
        m.t2_device_us = now;
        m.t3_device_us = now + DANI_FW_TIME_SYNC_TURNAROUND_US;
        dani_time_sync_response_pack(&m, p);
        send(fw, DANI_MSG_TIME_SYNC_RESPONSE_ID, p, sizeof p);
        break;
    }
    case DANI_MSG_STOP_ID:
        brake(fw);
        send_ack(fw, f);
        break;
    case DANI_MSG_ESTOP_ID:
        brake(fw);
        fw->state = (uint8_t)((fw->state & ~DANI_FW_ARMED) | DANI_FW_ESTOP);
        send_ack(fw, f);
        break;
    case DANI_MSG_ARM_ID:
        fw->state = (uint8_t)((fw->state & ~(DANI_FW_ESTOP | DANI_FW_FAILSAFE)) | DANI_FW_ARMED);
        fw->last_feed_us = now;
        send_ack(fw, f);
        break;
    case DANI_MSG_SWEEP_CONFIG_ID: cmd_sweep_config(fw, f, now); break;
    case DANI_MSG_SERVO_SET_ID: cmd_servo_set(fw, f, now); break;
    case DANI_MSG_PARAM_GET_ID: {
        dani_param_get_t m;
        dani_param_get_unpack(f->payload, &m);
        if (param_known(m.param_id)) {
            send_param_value(fw, m.param_id);
        } else {
            send_nack(fw, f, DANI_ERROR_CODE_UNKNOWN_PARAM);
        }
        break;
    }
    case DANI_MSG_PARAM_SET_ID: cmd_param_set(fw, f, now); break;
    default: send_nack(fw, f, DANI_ERROR_CODE_UNKNOWN_MESSAGE); break;
    }
}

/* -- entry points -------------------------------------------------------------------------- */

void dani_fw_init(dani_fw_t *fw, const dani_fw_config_t *cfg, const dani_hal_t *hal)
{
    uint8_t k;
    memset(fw, 0, sizeof *fw);
    fw->cfg = cfg;
    fw->hal = hal;
    dani_decoder_init(&fw->decoder);
    for (k = 0; k < DANI_FW_PARAM_COUNT; k++) {
        fw->params[k] = PARAMS[k].def;
    }
    fw->params[DANI_PARAM_FAILSAFE_TIMEOUT_MS - 1u] = cfg->failsafe_timeout_ms;
#if DANI_FW_SIM
    if (!cfg->sim_truth) {
        fw->params[DANI_PARAM_TRUTH_RATE_HZ - 1u] = 0;
    }
#else
    fw->params[DANI_PARAM_TRUTH_RATE_HZ - 1u] = 0;
    fw->params[DANI_PARAM_SONAR_NOISE_ENABLED - 1u] = 0;
#endif
    fw->now_us = hal->micros(hal->user);
    fw->sweep_min_cdeg = cfg->sweep_min_cdeg;
    fw->sweep_max_cdeg = cfg->sweep_max_cdeg;
    fw->sweep_step_cdeg = cfg->sweep_step_cdeg;
    fw->sample_period_ms = cfg->sample_period_ms;
    fw->sweep_dir = 1;
    fw->state = DANI_FW_SWEEPING;
    fw->servo_target_cdeg = cfg->sweep_min_cdeg; /* parked at the sweep start */
    fw->servo_from_cdeg = cfg->sweep_min_cdeg;
    fw->servo_move_us = fw->now_us;
    for (k = 0; k < DANI_FW_TASKS; k++) {
        schedule(fw, k, fw->now_us);
    }
    brake(fw);
    hal->servo_command(hal->user, cfg->sweep_min_cdeg);
}

void dani_fw_poll(dani_fw_t *fw)
{
    dani_frame_t frame;
    uint32_t now = fw->hal->micros(fw->hal->user);
    uint8_t contact = (uint8_t)(fw->hal->drive_state(fw->hal->user) & DANI_HAL_CONTACT);
    fw->now_us = now;
    if (contact && !(fw->state & DANI_FW_CONTACT)) {
        send_log(fw, "collision: the robot touched an obstacle", -1, NULL);
    }
    fw->state = (uint8_t)(contact ? (fw->state | DANI_FW_CONTACT) : (fw->state & ~DANI_FW_CONTACT));
    run_due(fw, now);
    sonar_collect(fw, now);
    while (fw->rx_tail != fw->rx_head) {
        uint8_t tail = fw->rx_tail;
        uint8_t byte = fw->rx_ring[tail];
        fw->rx_tail = (uint8_t)((tail + 1u) & RX_MASK);
        if (dani_decoder_push(&fw->decoder, byte, &frame) == DANI_RX_FRAME) {
            handle(fw, &frame, now);
        }
    }
}

size_t dani_fw_sizeof(void)
{
    return sizeof(dani_fw_t);
}

size_t dani_fw_config_sizeof(void)
{
    return sizeof(dani_fw_config_t);
}
