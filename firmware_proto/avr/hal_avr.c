/* The AVR board HAL (ATmega2560 and ATmega328P at 16 MHz); pins and settings in board.h.
 *
 * Interrupts here: Timer0 overflow (the clock) and compare A (a wake-up), the encoder edges,
 * the sonar echo edges. Each
 * is a few dozen cycles; the state they share with the main loop is read with interrupts off.
 */
#include "hal_avr.h"

#include <avr/interrupt.h>
#include <avr/io.h>
#include <util/atomic.h>
#include <util/delay.h>

#include "board.h"
#include "dani_msgs.h"

#if F_CPU != 16000000uL
#error "the timer settings assume a 16 MHz clock"
#endif

/* ---- microsecond clock: Timer0 at clk/64 (4 us), overflow every 256 ticks ---------------- */
static volatile uint32_t timer0_overflows;

ISR(TIMER0_OVF_vect)
{
    timer0_overflows++;
}

uint32_t hal_avr_micros(void)
{
    uint32_t ovf;
    uint8_t t;
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE)
    {
        ovf = timer0_overflows;
        t = TCNT0;
        /* an overflow not yet serviced: the count wrapped after we last counted it */
        if ((TIFR0 & _BV(TOV0)) && t < 255u) {
            ovf++;
        }
    }
    return ((ovf << 8) | t) * 4u;
}

/* Timer0's compare match A only wakes the main loop at a due time between two overflows. */
ISR(TIMER0_COMPA_vect)
{
    TIMSK0 &= (uint8_t)~_BV(OCIE0A);
}

uint8_t hal_avr_wake_at(uint32_t due_us)
{
    uint32_t ahead = due_us - hal_avr_micros();
    if (ahead == 0u || ahead >= 0x80000000uL) {
        return 0; /* due already */
    }
    if (ahead < 1000u) {
        /* at least 2 ticks ahead, so that TCNT0 cannot pass OCR0A while it is written */
        uint8_t ticks = (uint8_t)((ahead + 3u) / 4u);
        OCR0A = (uint8_t)(TCNT0 + (ticks < 2u ? 2u : ticks));
        TIFR0 = _BV(OCF0A);
        TIMSK0 |= _BV(OCIE0A);
    }
    return 1; /* further: the next overflow wakes the loop, which asks again */
}

static uint32_t hal_micros(void *user)
{
    (void)user;
    return hal_avr_micros();
}

/* ---- quadrature encoders: x4 decoding, one table for every edge of either channel -------- */
/* Index (previous AB << 2 | new AB): +1 forward, -1 backward, 0 none or a missed step. */
static const int8_t quad_step[16] = {0, 1, -1, 0, -1, 0, 0, 1, 1, 0, 0, -1, 0, -1, 1, 0};

typedef struct encoder {
    volatile int32_t count;
    uint8_t ab; /* last channel levels, A in bit 1 */
} encoder_t;

static encoder_t enc_left;
static encoder_t enc_right;

static inline uint8_t levels(uint8_t a, uint8_t b)
{
    return (uint8_t)((a ? 2u : 0u) | (b ? 1u : 0u));
}

static inline void encoder_edge(encoder_t *e, uint8_t a, uint8_t b)
{
    uint8_t ab = levels(a, b);
    e->count += quad_step[(e->ab << 2) | ab];
    e->ab = ab;
}

#define LEVEL(...) (PINREG_OF(__VA_ARGS__) & MASK_OF(__VA_ARGS__))
#define LEFT_EDGE() encoder_edge(&enc_left, LEVEL(BOARD(ENC_LEFT_A)), LEVEL(BOARD(ENC_LEFT_B)))
#define RIGHT_EDGE() encoder_edge(&enc_right, LEVEL(BOARD(ENC_RIGHT_A)), LEVEL(BOARD(ENC_RIGHT_B)))

static void encoders_start(void)
{
    enc_left.ab = levels(LEVEL(BOARD(ENC_LEFT_A)), LEVEL(BOARD(ENC_LEFT_B)));
    enc_right.ab = levels(LEVEL(BOARD(ENC_RIGHT_A)), LEVEL(BOARD(ENC_RIGHT_B)));
}

#if defined(__AVR_ATmega2560__)
ISR(INT4_vect) { LEFT_EDGE(); }
ISR(INT5_vect, ISR_ALIASOF(INT4_vect));
ISR(INT3_vect) { RIGHT_EDGE(); }
ISR(INT2_vect, ISR_ALIASOF(INT3_vect));

static void encoders_init(void)
{
    encoders_start();
    /* any logical change on INT2..INT5 */
    EICRA = (uint8_t)(_BV(ISC20) | _BV(ISC30));
    EICRB = (uint8_t)(_BV(ISC40) | _BV(ISC50));
    EIMSK = (uint8_t)(_BV(INT2) | _BV(INT3) | _BV(INT4) | _BV(INT5));
}
#else
ISR(PCINT2_vect)
{
    LEFT_EDGE();
    RIGHT_EDGE();
}

static void encoders_init(void)
{
    encoders_start();
    PCMSK2 = (uint8_t)(MASK_OF(BOARD(ENC_LEFT_A)) | MASK_OF(BOARD(ENC_LEFT_B)) |
                       MASK_OF(BOARD(ENC_RIGHT_A)) | MASK_OF(BOARD(ENC_RIGHT_B)));
    PCICR |= _BV(PCIE2);
}
#endif

static int32_t last_left;
static int32_t last_right;

static void hal_read_encoders(void *user, int32_t *left, int32_t *right)
{
    (void)user;
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE)
    {
        *left = enc_left.count;
        *right = enc_right.count;
    }
}

/* ---- motors: Timer2 fast PWM, 7.8 kHz; a direction pin each ---------------------------- */
static uint8_t duty_left;
static uint8_t duty_right;

static uint8_t duty_of(int16_t mrad_s)
{
    int32_t speed = mrad_s < 0 ? -(int32_t)mrad_s : mrad_s;
    if (speed >= BOARD_WHEEL_FULL_SPEED_MRAD_S) {
        return 255u;
    }
    return (uint8_t)((speed * 255L + BOARD_WHEEL_FULL_SPEED_MRAD_S / 2) / BOARD_WHEEL_FULL_SPEED_MRAD_S);
}

static void hal_set_wheels(void *user, int16_t left_mrad_s, int16_t right_mrad_s)
{
    uint8_t com = 0;
    (void)user;
    duty_left = duty_of(left_mrad_s);
    duty_right = duty_of(right_mrad_s);
    if (left_mrad_s < 0) {
        PORT_OF(BOARD(MOTOR_LEFT_DIR)) |= MASK_OF(BOARD(MOTOR_LEFT_DIR));
    } else {
        PORT_OF(BOARD(MOTOR_LEFT_DIR)) &= (uint8_t)~MASK_OF(BOARD(MOTOR_LEFT_DIR));
    }
    if (right_mrad_s < 0) {
        PORT_OF(BOARD(MOTOR_RIGHT_DIR)) |= MASK_OF(BOARD(MOTOR_RIGHT_DIR));
    } else {
        PORT_OF(BOARD(MOTOR_RIGHT_DIR)) &= (uint8_t)~MASK_OF(BOARD(MOTOR_RIGHT_DIR));
    }
    OCR2A = duty_left;
    OCR2B = duty_right;
    /* Fast PWM at OCR 0 still pulses once a period: a stopped wheel's pin is disconnected from
     * the timer and held low; with both stopped the timer stops too. */
    if (duty_left) {
        com |= _BV(COM2A1);
    }
    if (duty_right) {
        com |= _BV(COM2B1);
    }
    TCCR2A = (uint8_t)(com | _BV(WGM21) | _BV(WGM20));
    TCCR2B = com ? _BV(CS21) : 0u; /* clk/8 */
}

static void motors_init(void)
{
    PORT_OF(BOARD(MOTOR_LEFT_PWM)) &= (uint8_t)~MASK_OF(BOARD(MOTOR_LEFT_PWM));
    PORT_OF(BOARD(MOTOR_RIGHT_PWM)) &= (uint8_t)~MASK_OF(BOARD(MOTOR_RIGHT_PWM));
    DDR_OF(BOARD(MOTOR_LEFT_PWM)) |= MASK_OF(BOARD(MOTOR_LEFT_PWM));
    DDR_OF(BOARD(MOTOR_RIGHT_PWM)) |= MASK_OF(BOARD(MOTOR_RIGHT_PWM));
    DDR_OF(BOARD(MOTOR_LEFT_DIR)) |= MASK_OF(BOARD(MOTOR_LEFT_DIR));
    DDR_OF(BOARD(MOTOR_RIGHT_DIR)) |= MASK_OF(BOARD(MOTOR_RIGHT_DIR));
    hal_set_wheels(NULL, 0, 0);
}

static uint8_t hal_drive_state(void *user)
{
    int32_t left;
    int32_t right;
    uint8_t moving;
    hal_read_encoders(user, &left, &right);
    moving = (uint8_t)(duty_left || duty_right || left != last_left || right != last_right);
    last_left = left;
    last_right = right;
    return moving ? DANI_HAL_MOVING : 0u; /* no bumper on this board: never CONTACT */
}

/* ---- servo: Timer1 fast PWM, TOP = ICR1 = 20 ms at 0.5 us ------------------------------ */
static void hal_servo_command(void *user, int16_t angle_cdeg)
{
    int32_t us = BOARD_SERVO_CENTER_US + (int32_t)angle_cdeg * BOARD_SERVO_US_PER_90_DEG / 9000L;
    (void)user;
    OCR1A = (uint16_t)(us * 2);
}

static void servo_init(void)
{
    DDR_OF(BOARD(SERVO)) |= MASK_OF(BOARD(SERVO));
    ICR1 = 39999u;
    hal_servo_command(NULL, 0);
    TCCR1A = (uint8_t)(_BV(COM1A1) | _BV(WGM11));
    TCCR1B = (uint8_t)(_BV(WGM13) | _BV(WGM12) | _BV(CS11)); /* mode 14, clk/8 */
}

/* ---- sonar: one ping, both echo edges timestamped in the pin-change interrupt ---------- */
enum { SONAR_IDLE, SONAR_WAIT_RISE, SONAR_WAIT_FALL, SONAR_DONE };

static volatile uint8_t sonar_state;
volatile uint8_t hal_avr_event; /* an echo ended: the main loop has something to collect */
static uint32_t sonar_start_us;
static volatile uint32_t echo_rise_us;
static volatile uint32_t echo_fall_us;

#if defined(__AVR_ATmega2560__)
#define ECHO_PCMSK PCMSK0
#define ECHO_PCIE PCIE0
#define ECHO_VECT PCINT0_vect
#else
#define ECHO_PCMSK PCMSK1
#define ECHO_PCIE PCIE1
#define ECHO_VECT PCINT1_vect
#endif

ISR(ECHO_VECT)
{
    uint8_t high = (uint8_t)(LEVEL(BOARD(SONAR_ECHO)) != 0);
    if (sonar_state == SONAR_WAIT_RISE && high) {
        echo_rise_us = hal_avr_micros();
        sonar_state = SONAR_WAIT_FALL;
    } else if (sonar_state == SONAR_WAIT_FALL && !high) {
        echo_fall_us = hal_avr_micros();
        sonar_state = SONAR_DONE;
        hal_avr_event = 1;
        ECHO_PCMSK &= (uint8_t)~MASK_OF(BOARD(SONAR_ECHO));
    }
}

static void hal_sonar_start(void *user)
{
    (void)user;
    ECHO_PCMSK &= (uint8_t)~MASK_OF(BOARD(SONAR_ECHO));
#if BOARD_SONAR_HCSR04
    PORT_OF(BOARD(SONAR_TRIG)) |= MASK_OF(BOARD(SONAR_TRIG));
    _delay_us(10);
    PORT_OF(BOARD(SONAR_TRIG)) &= (uint8_t)~MASK_OF(BOARD(SONAR_TRIG));
#else
    /* PING))): a 5 us pulse out on SIG, then the same pin listens */
    PORT_OF(BOARD(SONAR_ECHO)) |= MASK_OF(BOARD(SONAR_ECHO));
    DDR_OF(BOARD(SONAR_ECHO)) |= MASK_OF(BOARD(SONAR_ECHO));
    _delay_us(5);
    PORT_OF(BOARD(SONAR_ECHO)) &= (uint8_t)~MASK_OF(BOARD(SONAR_ECHO));
    DDR_OF(BOARD(SONAR_ECHO)) &= (uint8_t)~MASK_OF(BOARD(SONAR_ECHO));
#endif
    sonar_start_us = hal_avr_micros();
    sonar_state = SONAR_WAIT_RISE;
    ECHO_PCMSK |= MASK_OF(BOARD(SONAR_ECHO));
}

static uint8_t hal_sonar_read(void *user, uint16_t *range_mm, uint8_t *status)
{
    uint8_t state;
    uint32_t rise;
    uint32_t fall;
    uint32_t now = hal_avr_micros();
    uint32_t mm;
    (void)user;
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE)
    {
        state = sonar_state;
        rise = echo_rise_us;
        fall = echo_fall_us;
    }
    if (state == SONAR_WAIT_RISE && now - sonar_start_us < BOARD_ECHO_START_TIMEOUT_US) {
        return DANI_HAL_SONAR_PENDING;
    }
    if (state == SONAR_WAIT_FALL && now - rise < BOARD_ECHO_LENGTH_TIMEOUT_US) {
        return DANI_HAL_SONAR_PENDING;
    }
    ECHO_PCMSK &= (uint8_t)~MASK_OF(BOARD(SONAR_ECHO));
    sonar_state = SONAR_IDLE;
    if (state != SONAR_DONE) {
        *range_mm = BOARD_SONAR_MAX_RANGE_MM;
        *status = DANI_SONAR_STATUS_NO_ECHO;
        return DANI_HAL_SONAR_READY;
    }
    /* there and back: half the path at the speed of sound */
    mm = (fall - rise) * BOARD_SOUND_MM_PER_MS / 2000u;
    if (mm < BOARD_SONAR_MIN_RANGE_MM) {
        *range_mm = BOARD_SONAR_MIN_RANGE_MM;
        *status = DANI_SONAR_STATUS_OUT_OF_RANGE;
    } else if (mm > BOARD_SONAR_MAX_RANGE_MM) {
        *range_mm = BOARD_SONAR_MAX_RANGE_MM;
        *status = DANI_SONAR_STATUS_OUT_OF_RANGE;
    } else {
        *range_mm = (uint16_t)mm;
        *status = DANI_SONAR_STATUS_OK;
    }
    return DANI_HAL_SONAR_READY;
}

uint32_t hal_avr_sonar_deadline(void)
{
    uint32_t rise;
    uint8_t state;
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE)
    {
        state = sonar_state;
        rise = echo_rise_us;
    }
    if (state == SONAR_WAIT_FALL) {
        return rise + BOARD_ECHO_LENGTH_TIMEOUT_US;
    }
    /* waiting for the echo to start, or done: the edge's interrupt wakes the loop first */
    return sonar_start_us + BOARD_ECHO_START_TIMEOUT_US;
}

static void sonar_init(void)
{
#if BOARD_SONAR_HCSR04
    DDR_OF(BOARD(SONAR_TRIG)) |= MASK_OF(BOARD(SONAR_TRIG));
#endif
    DDR_OF(BOARD(SONAR_ECHO)) &= (uint8_t)~MASK_OF(BOARD(SONAR_ECHO));
    PCICR |= _BV(ECHO_PCIE);
}

/* ---- battery: one ADC conversion (104 us) against AVcc ---------------------------------- */
static uint16_t hal_battery_mv(void *user)
{
    (void)user;
    ADMUX = (uint8_t)(_BV(REFS0) | (BOARD(BATTERY_ADC) & 0x07u));
    ADCSRA |= _BV(ADSC);
    while (ADCSRA & _BV(ADSC)) {
    }
    return (uint16_t)((uint32_t)ADC * BOARD_BATTERY_FULL_SCALE_MV / 1023u);
}

static void adc_init(void)
{
    ADCSRA = (uint8_t)(_BV(ADEN) | _BV(ADPS2) | _BV(ADPS1) | _BV(ADPS0)); /* clk/128 */
}

/* ---- the table ---------------------------------------------------------------------------- */
void hal_avr_init(dani_hal_t *hal)
{
    TCCR0A = 0;
    TCCR0B = (uint8_t)(_BV(CS01) | _BV(CS00)); /* clk/64 */
    TIMSK0 = _BV(TOIE0);
    motors_init();
    servo_init();
    encoders_init();
    sonar_init();
    adc_init();
    hal->user = NULL;
    hal->micros = hal_micros;
    hal->set_wheels = hal_set_wheels;
    hal->read_encoders = hal_read_encoders;
    hal->drive_state = hal_drive_state;
    hal->battery_mv = hal_battery_mv;
    hal->servo_command = hal_servo_command;
    hal->sonar_start = hal_sonar_start;
    hal->sonar_read = hal_sonar_read;
    hal->tx_ready = NULL; /* main.c sets it: it owns the UART */
}
