/* A simulated robot around the real AVR firmware: simavr runs the board's ELF, its UART0 is a
 * pty (simavr's uart_pty part) and a small model closes the loop on the pins of board.h.
 *
 *   avr_robot [-m atmega2560|atmega328p] [-w WALL_MM] [-b BATTERY_MV] [-s] [-v] FIRMWARE.elf
 *
 * The first line on stdout is `PORT <pty path>`, as the mock device prints; connect dani-hil
 * to that path. The model, stepped every 100 us of simulated time (5 ms while both wheels
 * stand still):
 *   motors   each wheel turns at (PWM duty) x BOARD_WHEEL_FULL_SPEED_MRAD_S, its sign from the
 *            direction pin; the duty is the Timer2 compare value while its output is connected
 *   encoders the wheel angle in ticks (BOARD_TICKS_PER_REV a turn), driven onto the A/B pins
 *            as quadrature, one edge at a time
 *   sonar    a wall WALL_MM away whatever the servo angle (0: nothing to hear): 750 us after a
 *            trigger pulse ends (on TRIG, or on the PING)))'s single pin) the echo pin goes
 *            high for the round trip at 343 m/s
 *   battery  BATTERY_MV through the board's divider on its ADC pin
 * On stderr, one line per change of the motor outputs, in simulated time:
 *   MOTORS t_us=T left=DUTY right=DUTY since_rx_us=U
 * (DUTY signed by direction, U the time since the last byte reached the MCU's UART), so a
 * test can measure the failsafe on the device's clock; with -v also one line per change of the
 * servo pulse (Timer1's compare value, 0.5 us a count):
 *   SERVO t_us=T pulse_us=P SIGTERM or SIGINT ends the run; -s then
 * prints the RAM use with the deepest stack seen (painted at start, see avr_stack.h).
 */
#include <fcntl.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "avr_adc.h"
#include "avr_extint.h"
#include "avr_ioport.h"
#include "avr_uart.h"
#include "sim_avr.h"
#include "sim_elf.h"
#include "sim_time.h"
#include "uart_pty.h"

#include "avr_stack.h"
#include "board.h"

/* Model steps: short while a wheel turns (an encoder edge at most every 270 us at full
 * speed), long while both stand, since every step also ends a stretch of simavr's sleep. */
#define STEP_US 100u
#define IDLE_STEP_US 5000u
#define ECHO_DELAY_US 750u
#define TWO_PI 6.283185307179586

/* Timer2's registers (data space), the same on the ATmega328P and the ATmega2560. */
#define TCCR2A_ADDR 0xB0u
#define OCR2A_ADDR 0xB3u
#define OCR2B_ADDR 0xB4u
#define COM2A1_MASK 0x80u
#define COM2B1_MASK 0x20u
#define OCR1AL_ADDR 0x88u
#define OCR1AH_ADDR 0x89u

typedef struct pin {
    char port;
    uint8_t bit;
    avr_irq_t *irq;
} pin_t;

typedef struct board_pins {
    pin_t enc[2][2]; /* [left, right][A, B] */
    pin_t dir[2];
    pin_t echo;
    pin_t trig;
    int battery_adc;
} board_pins_t;

typedef struct wheel {
    double angle_ticks; /* the wheel's angle in encoder ticks */
    long ticks;         /* the count on the pins */
} wheel_t;

typedef struct robot {
    avr_t *avr;
    board_pins_t pins;
    wheel_t wheel[2];
    int duty[2]; /* signed, as last reported */
    uint32_t wall_mm;
    uint64_t last_rx_cycle;
    uint64_t last_step_cycle;
    int echo_driving; /* the model is setting the echo pin: not a trigger */
    int echo_pending;
    int verbose;
    unsigned servo_ocr;
} robot_t;

static volatile sig_atomic_t stop_requested;

static void on_signal(int sig)
{
    (void)sig;
    stop_requested = 1;
}

static uint64_t now_us(const robot_t *r)
{
    return avr_cycles_to_usec(r->avr, r->avr->cycle);
}

#define PIN_OF_(p, b) {(#p[0]), (b), NULL}
#define PIN_OF(...) PIN_OF_(__VA_ARGS__)

static int board_for(const char *mcu, board_pins_t *b)
{
    if (strcmp(mcu, "atmega2560") == 0) {
        board_pins_t mega = {{{PIN_OF(MEGA_ENC_LEFT_A), PIN_OF(MEGA_ENC_LEFT_B)},
                              {PIN_OF(MEGA_ENC_RIGHT_A), PIN_OF(MEGA_ENC_RIGHT_B)}},
                             {PIN_OF(MEGA_MOTOR_LEFT_DIR), PIN_OF(MEGA_MOTOR_RIGHT_DIR)},
                             PIN_OF(MEGA_SONAR_ECHO),
                             PIN_OF(MEGA_SONAR_TRIG),
                             MEGA_BATTERY_ADC};
        *b = mega;
        return 0;
    }
    if (strcmp(mcu, "atmega328p") == 0) {
        board_pins_t uno = {{{PIN_OF(UNO_ENC_LEFT_A), PIN_OF(UNO_ENC_LEFT_B)},
                             {PIN_OF(UNO_ENC_RIGHT_A), PIN_OF(UNO_ENC_RIGHT_B)}},
                            {PIN_OF(UNO_MOTOR_LEFT_DIR), PIN_OF(UNO_MOTOR_RIGHT_DIR)},
                            PIN_OF(UNO_SONAR_ECHO),
                            PIN_OF(UNO_SONAR_TRIG),
                            UNO_BATTERY_ADC};
        *b = uno;
        return 0;
    }
    return -1;
}

static void pin_attach(avr_t *avr, pin_t *p)
{
    p->irq = avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ(p->port), p->bit);
    if (p->irq == NULL) {
        fprintf(stderr, "avr_robot: error: no pin P%c%u on %s\n", p->port, p->bit, avr->mmcu);
        exit(2);
    }
}

static int port_bit(avr_t *avr, const pin_t *p)
{
    avr_ioport_state_t st;
    if (avr_ioctl(avr, AVR_IOCTL_IOPORT_GETSTATE(p->port), &st) != 0) {
        return 0;
    }
    return (int)((st.port >> p->bit) & 1u);
}

/* Quadrature levels (A << 1 | B) of a count: 00, 01, 11, 10 counting up. */
static unsigned quad_levels(long count)
{
    static const unsigned seq[4] = {0u, 1u, 3u, 2u};
    return seq[(unsigned long)count & 3u];
}

static void wheel_step(robot_t *r, int side, int duty, double dt_s)
{
    wheel_t *w = &r->wheel[side];
    double rad_s = (double)duty / 255.0 * (double)BOARD_WHEEL_FULL_SPEED_MRAD_S / 1000.0;
    long target;
    w->angle_ticks += rad_s * (double)BOARD_TICKS_PER_REV / TWO_PI * dt_s;
    target = (long)(w->angle_ticks >= 0 ? w->angle_ticks : w->angle_ticks - 1.0);
    while (w->ticks != target) {
        unsigned before = quad_levels(w->ticks);
        unsigned after;
        w->ticks += target > w->ticks ? 1 : -1;
        after = quad_levels(w->ticks);
        if ((before ^ after) & 2u) {
            avr_raise_irq(r->pins.enc[side][0].irq, (after >> 1) & 1u);
        }
        if ((before ^ after) & 1u) {
            avr_raise_irq(r->pins.enc[side][1].irq, after & 1u);
        }
    }
}

static void report_motors(robot_t *r, int left, int right)
{
    if (left == r->duty[0] && right == r->duty[1]) {
        return;
    }
    r->duty[0] = left;
    r->duty[1] = right;
    fprintf(stderr, "MOTORS t_us=%llu left=%d right=%d since_rx_us=%llu\n",
            (unsigned long long)now_us(r), left, right,
            (unsigned long long)avr_cycles_to_usec(r->avr, r->avr->cycle - r->last_rx_cycle));
    fflush(stderr);
}

static avr_cycle_count_t model_step(avr_t *avr, avr_cycle_count_t when, void *param)
{
    robot_t *r = param;
    /* the duties in force since the last step drove the wheels until now */
    double dt_s = (double)(when - r->last_step_cycle) / (double)avr->frequency;
    uint8_t tccr = avr->data[TCCR2A_ADDR];
    int left = (tccr & COM2A1_MASK) ? avr->data[OCR2A_ADDR] : 0;
    int right = (tccr & COM2B1_MASK) ? avr->data[OCR2B_ADDR] : 0;
    if (port_bit(avr, &r->pins.dir[0])) {
        left = -left;
    }
    if (port_bit(avr, &r->pins.dir[1])) {
        right = -right;
    }
    wheel_step(r, 0, r->duty[0], dt_s);
    wheel_step(r, 1, r->duty[1], dt_s);
    r->last_step_cycle = when;
    report_motors(r, left, right);
    if (r->verbose) {
        unsigned ocr = (unsigned)avr->data[OCR1AL_ADDR] | ((unsigned)avr->data[OCR1AH_ADDR] << 8);
        if (ocr != r->servo_ocr) {
            r->servo_ocr = ocr;
            fprintf(stderr, "SERVO t_us=%llu pulse_us=%u\n", (unsigned long long)now_us(r), ocr / 2u);
        }
    }
    return when + avr_usec_to_cycles(avr, left || right ? STEP_US : IDLE_STEP_US);
}

static avr_cycle_count_t echo_end(avr_t *avr, avr_cycle_count_t when, void *param)
{
    robot_t *r = param;
    (void)avr;
    r->echo_driving = 1;
    avr_raise_irq(r->pins.echo.irq, 0);
    r->echo_driving = 0;
    r->echo_pending = 0;
    (void)when;
    return 0;
}

static avr_cycle_count_t echo_start(avr_t *avr, avr_cycle_count_t when, void *param)
{
    robot_t *r = param;
    uint32_t round_trip_us = (uint32_t)((uint64_t)r->wall_mm * 2000u / 343u);
    (void)when;
    r->echo_driving = 1;
    avr_raise_irq(r->pins.echo.irq, 1);
    r->echo_driving = 0;
    avr_cycle_timer_register_usec(avr, round_trip_us, echo_end, r);
    return 0;
}

/* A trigger pulse ended (TRIG, or the PING)))'s pin driven by the MCU): schedule the echo. */
static void on_trigger_pin(avr_irq_t *irq, uint32_t value, void *param)
{
    robot_t *r = param;
    (void)irq;
    if (r->echo_driving || value != 0 || r->echo_pending || r->wall_mm == 0) {
        return;
    }
    r->echo_pending = 1;
    avr_cycle_timer_register_usec(r->avr, ECHO_DELAY_US, echo_start, r);
}

static void on_uart_input(avr_irq_t *irq, uint32_t value, void *param)
{
    robot_t *r = param;
    (void)irq;
    (void)value;
    r->last_rx_cycle = r->avr->cycle;
}

static void usage(void)
{
    fprintf(stderr, "usage: avr_robot [-m atmega2560|atmega328p] [-w WALL_MM] [-b BATTERY_MV] [-s] "
                    "[-v] FIRMWARE.elf\n");
    exit(2);
}

int main(int argc, char **argv)
{
    const char *mcu = "atmega2560";
    long wall_mm = 1000;
    long battery_mv = 12000;
    int paint = 0;
    int opt;
    int saved_stdout;
    int devnull;
    int k;
    int state;
    elf_firmware_t fw;
    static robot_t r;
    static uart_pty_t pty;
    avr_stack_t stack;
    char link[64];
    char target[128];
    ssize_t n;
    struct sigaction sa;

    while ((opt = getopt(argc, argv, "m:w:b:sv")) != -1) {
        switch (opt) {
        case 'm': mcu = optarg; break;
        case 'w': wall_mm = strtol(optarg, NULL, 10); break;
        case 'b': battery_mv = strtol(optarg, NULL, 10); break;
        case 's': paint = 1; break;
        case 'v': r.verbose = 1; break;
        default: usage();
        }
    }
    if (optind != argc - 1) {
        usage();
    }
    if (wall_mm < 0 || wall_mm > 60000) {
        fprintf(stderr, "avr_robot: error: -w must be 0..60000 mm, got %ld\n", wall_mm);
        return 2;
    }
    if (battery_mv < 0 || (unsigned long)battery_mv > BOARD_BATTERY_FULL_SCALE_MV) {
        fprintf(stderr, "avr_robot: error: -b must be 0..%lu mV, got %ld\n",
                (unsigned long)BOARD_BATTERY_FULL_SCALE_MV, battery_mv);
        return 2;
    }
    if (board_for(mcu, &r.pins) != 0) {
        fprintf(stderr, "avr_robot: error: no board for %s (atmega2560 or atmega328p)\n", mcu);
        return 2;
    }
    if (access(argv[optind], R_OK) != 0) {
        fprintf(stderr, "avr_robot: error: cannot read %s\n", argv[optind]);
        return 2;
    }
    r.wall_mm = (uint32_t)wall_mm;

    /* simavr and uart_pty chat on stdout, which must start with our PORT line: silence them
     * (their errors go to stderr) */
    fflush(stdout);
    saved_stdout = dup(STDOUT_FILENO);
    devnull = open("/dev/null", O_WRONLY);
    dup2(devnull, STDOUT_FILENO);
    close(devnull);
    memset(&fw, 0, sizeof fw);
    if (elf_read_firmware(argv[optind], &fw) != 0) {
        fprintf(stderr, "avr_robot: error: cannot load %s\n", argv[optind]);
        return 2;
    }
    r.avr = avr_make_mcu_by_name(mcu);
    if (r.avr == NULL) {
        fprintf(stderr, "avr_robot: error: simavr does not know %s\n", mcu);
        return 2;
    }
    avr_init(r.avr);
    r.avr->frequency = 16000000u;
    r.avr->log = LOG_ERROR;
    r.avr->vcc = r.avr->avcc = r.avr->aref = 5000u;
    avr_load_firmware(r.avr, &fw);
    if (paint) {
        avr_stack_paint(r.avr, &stack, argv[optind]);
    }
    uart_pty_init(r.avr, &pty);
    uart_pty_connect(&pty, '0');
    fflush(stdout);
    dup2(saved_stdout, STDOUT_FILENO);
    close(saved_stdout);
    /* uart_pty also links /tmp/simavr-uart0 to its pty; that name is shared by every
     * simulator on the machine, so drop it when it is ours */
    snprintf(link, sizeof link, "/tmp/simavr-uart0");
    n = readlink(link, target, sizeof target - 1);
    if (n > 0) {
        target[n] = '\0';
        if (strcmp(target, pty.port[0].slavename) == 0) {
            unlink(link);
        }
    }

    pin_attach(r.avr, &r.pins.enc[0][0]);
    pin_attach(r.avr, &r.pins.enc[0][1]);
    pin_attach(r.avr, &r.pins.enc[1][0]);
    pin_attach(r.avr, &r.pins.enc[1][1]);
    pin_attach(r.avr, &r.pins.dir[0]);
    pin_attach(r.avr, &r.pins.dir[1]);
    pin_attach(r.avr, &r.pins.echo);
    pin_attach(r.avr, &r.pins.trig);
    avr_irq_register_notify(r.pins.echo.irq, on_trigger_pin, &r);
    avr_irq_register_notify(r.pins.trig.irq, on_trigger_pin, &r);
    avr_irq_register_notify(avr_io_getirq(r.avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT),
                            on_uart_input, &r);
    avr_raise_irq(avr_io_getirq(r.avr, AVR_IOCTL_ADC_GETIRQ, ADC_IRQ_ADC0 + r.pins.battery_adc),
                  (uint32_t)((unsigned long)battery_mv * 5000uL / BOARD_BATTERY_FULL_SCALE_MV));
    avr_cycle_timer_register_usec(r.avr, STEP_US, model_step, &r);
    /* simavr polls an INTn pin held low every cycle while INTn is in level mode (the reset
     * state), masked or not: on the Uno the left encoder's A (INT0) made that 10 million
     * one-cycle sleeps a second. The firmware never uses level mode. */
    for (k = 0; k < 8; k++) {
        avr_extint_set_strict_lvl_trig(r.avr, (uint8_t)k, 0);
    }

    memset(&sa, 0, sizeof sa);
    sa.sa_handler = on_signal;
    sigaction(SIGTERM, &sa, NULL);
    sigaction(SIGINT, &sa, NULL);
    signal(SIGPIPE, SIG_IGN);

    printf("PORT %s\n", pty.port[0].slavename);
    fflush(stdout);

    /* simavr paces itself to the wall clock while the firmware sleeps between polls */
    state = cpu_Running;
    while (!stop_requested && state != cpu_Done && state != cpu_Crashed) {
        state = avr_run(r.avr);
    }
    if (paint) {
        avr_stack_report(r.avr, &stack, stderr);
    }
    if (state == cpu_Crashed || state == cpu_Done) {
        fprintf(stderr, "avr_robot: error: the firmware %s at t=%.3f s\n",
                state == cpu_Crashed ? "crashed" : "stopped", (double)now_us(&r) / 1e6);
        return 1;
    }
    return 0;
}
