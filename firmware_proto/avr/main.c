/* The dani-hil firmware on an AVR board: the portable core (firmware/dani_fw.c) with the AVR
 * HAL (hal_avr.c) and UART0 at 115200 baud, interrupt-driven through the core's rings.
 *
 * The main loop polls the core, then sleeps (idle mode) until the next interrupt: a received
 * byte, an echo edge, Timer0's overflow (every 1.024 ms) or its compare match set for the
 * core's next due time, so that the periodic messages and the failsafe run on time (to the
 * clock's 4 us plus the poll), not up to an overflow late. A watchdog (120 ms) resets a board whose loop stopped; the
 * next STATUS then carries WATCHDOG.
 */
#include <avr/interrupt.h>
#include <avr/io.h>
#include <avr/sleep.h>
#include <avr/wdt.h>

#include "board.h"
#include "dani_fw.h"
#include "hal_avr.h"

#if defined(__AVR_ATmega2560__)
#define UART_RX_VECT USART0_RX_vect
#define UART_UDRE_VECT USART0_UDRE_vect
#else
#define UART_RX_VECT USART_RX_vect
#define UART_UDRE_VECT USART_UDRE_vect
#endif

static dani_fw_t fw;
static dani_hal_t hal;

static const dani_fw_config_t config = {
    .device_name = BOARD_DEVICE_NAME,
    .firmware_version = BOARD_FIRMWARE_VERSION,
    .ticks_per_rev = BOARD_TICKS_PER_REV,
    .wheel_radius_left_um = BOARD_WHEEL_RADIUS_UM,
    .wheel_radius_right_um = BOARD_WHEEL_RADIUS_UM,
    .half_wheelbase_um = BOARD_HALF_WHEELBASE_UM,
    .sonar_min_range_mm = BOARD_SONAR_MIN_RANGE_MM,
    .sonar_max_range_mm = BOARD_SONAR_MAX_RANGE_MM,
    .sonar_beam_width_cdeg = BOARD_SONAR_BEAM_WIDTH_CDEG,
    .servo_limit_min_cdeg = -BOARD_SERVO_LIMIT_CDEG,
    .servo_limit_max_cdeg = BOARD_SERVO_LIMIT_CDEG,
    .servo_slew_cdeg_s = BOARD_SERVO_SLEW_CDEG_S,
    .min_sample_period_ms = BOARD_MIN_SAMPLE_PERIOD_MS,
    /* the sweep at power-up: the full range in 3 degree steps, a ping every 80 ms */
    .sweep_min_cdeg = -BOARD_SERVO_LIMIT_CDEG,
    .sweep_max_cdeg = BOARD_SERVO_LIMIT_CDEG,
    .sweep_step_cdeg = 300u,
    .sample_period_ms = 80u,
    .failsafe_timeout_ms = DANI_PARAM_FAILSAFE_TIMEOUT_MS_DEFAULT,
};

ISR(UART_RX_VECT)
{
    uint8_t byte = UDR0;
    (void)dani_fw_rx_push(&fw, byte); /* a full ring counts the loss itself */
}

ISR(UART_UDRE_VECT)
{
    uint8_t byte;
    if (dani_fw_tx_pop(&fw, &byte)) {
        UDR0 = byte;
    } else {
        UCSR0B &= (uint8_t)~_BV(UDRIE0);
    }
}

static void uart_tx_ready(void *user)
{
    (void)user;
    UCSR0B |= _BV(UDRIE0);
}

/* When the core next has something to do. While a ping is out it asks to be polled at once
 * (dani_fw_next_due_us() returns the last poll's time); the echo's interrupts wake the loop
 * then, and the wake-up is set for the earliest periodic task or the echo's timeout. */
static uint32_t next_due(void)
{
    uint32_t due;
    uint8_t k;
    if (!(fw.state & DANI_FW_PINGING)) {
        return dani_fw_next_due_us(&fw);
    }
    due = hal_avr_sonar_deadline();
    for (k = 0; k < DANI_FW_TASKS; k++) {
        if ((fw.task_on & (1u << k)) && (int32_t)(fw.next_us[k] - due) < 0) {
            due = fw.next_us[k];
        }
    }
    if (fw.state & DANI_FW_ARMED) {
        uint32_t failsafe = fw.last_feed_us +
                            (uint32_t)dani_fw_param(&fw, DANI_PARAM_FAILSAFE_TIMEOUT_MS) * 1000uL;
        if ((int32_t)(failsafe - due) < 0) {
            due = failsafe;
        }
    }
    return due;
}

static void uart_init(void)
{
    /* U2X: 16 MHz / (8 * (16 + 1)) = 117647 baud, 2.1 % from 115200 as on every Arduino */
    UCSR0A = _BV(U2X0);
    UBRR0 = (uint16_t)((F_CPU / 8u + BOARD_UART_BAUD / 2u) / BOARD_UART_BAUD - 1u);
    UCSR0C = (uint8_t)(_BV(UCSZ01) | _BV(UCSZ00));
    UCSR0B = (uint8_t)(_BV(RXEN0) | _BV(TXEN0) | _BV(RXCIE0));
}

int main(void)
{
    uint32_t due;
    uint8_t reset_cause = MCUSR;
    MCUSR = 0;
    wdt_enable(WDTO_120MS);
    hal_avr_init(&hal);
    hal.tx_ready = uart_tx_ready;
    uart_init();
    dani_fw_init(&fw, &config, &hal);
    if (reset_cause & _BV(WDRF)) {
        dani_fw_note_watchdog(&fw);
    }
    set_sleep_mode(SLEEP_MODE_IDLE);
    sei();
    for (;;) {
        wdt_reset();
        hal_avr_event = 0; /* before the poll: an echo that ends during it keeps us awake */
        dani_fw_poll(&fw);
        if (dani_fw_tx_pending(&fw)) {
            UCSR0B |= _BV(UDRIE0);
        }
        /* worked out with interrupts on (a few hundred cycles): an echo edge timed late
         * would be a wrong range */
        due = next_due();
        cli();
        if (!hal_avr_event && dani_fw_rx_room(&fw) == DANI_FW_RX_RING_SIZE - 1u &&
            hal_avr_wake_at(due)) {
            /* nothing received and nothing due: sleep; sei then sleep run back to back, so
             * an interrupt that comes now still wakes us */
            sleep_enable();
            sei();
            sleep_cpu();
            sleep_disable();
        }
        sei();
    }
}
