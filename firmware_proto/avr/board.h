/* Boards for the dani-hil firmware on AVR: every pin assignment and the robot's settings.
 *
 * Two boards: the Arduino Mega 2560 (ATmega2560) and the Arduino Uno / Nano (ATmega328P). A pin
 * is written PORT_LETTER, BIT (e.g. `E, 4` is PE4, the Mega's D2); the wiring table in
 * firmware_proto/PORTING.md lists the same pins by their Arduino names. The simulated robot
 * (sim/avr_robot.c) reads this header too, so the harness drives the pins the firmware reads.
 *
 * Timers are fixed by the code (avr/hal_avr.c), so the PWM pins are the timers' output-compare
 * pins and cannot move without changing the timer:
 *   Timer0  the microsecond clock (normal mode, clk/64: 4 us ticks, overflow every 1.024 ms);
 *           its compare A wakes the main loop when the core is next due
 *   Timer1  the sonar servo: 50 Hz fast PWM on OC1A, 0.5 us resolution
 *   Timer2  the two motor PWMs: 7.8 kHz fast PWM on OC2A (left) and OC2B (right)
 * Encoders: Mega on external interrupts INT2..INT5 (both edges, both channels: x4 decoding);
 * Uno on one pin-change interrupt (PCINT2, port D) for all four channels.
 * Sonar echo: a pin-change interrupt timestamps both edges with the microsecond clock.
 */
#ifndef DANI_AVR_BOARD_H
#define DANI_AVR_BOARD_H

/* ---- Arduino Mega 2560 ------------------------------------------------------------------- */
#define MEGA_ENC_LEFT_A E, 4   /* D2  INT4 */
#define MEGA_ENC_LEFT_B E, 5   /* D3  INT5 */
#define MEGA_ENC_RIGHT_A D, 3  /* D18 INT3 */
#define MEGA_ENC_RIGHT_B D, 2  /* D19 INT2 */
#define MEGA_MOTOR_LEFT_PWM B, 4  /* D10 OC2A */
#define MEGA_MOTOR_RIGHT_PWM H, 6 /* D9  OC2B */
#define MEGA_MOTOR_LEFT_DIR H, 4  /* D7 */
#define MEGA_MOTOR_RIGHT_DIR H, 5 /* D8 */
#define MEGA_SERVO B, 5       /* D11 OC1A */
#define MEGA_SONAR_ECHO B, 6  /* D12 PCINT6: PING))) SIG, or HC-SR04 ECHO */
#define MEGA_SONAR_TRIG A, 0  /* D22: HC-SR04 TRIG (unused with a PING))) */
#define MEGA_BATTERY_ADC 2    /* A2, through the divider below */

/* ---- Arduino Uno / Nano ------------------------------------------------------------------ */
#define UNO_ENC_LEFT_A D, 2   /* D2 PCINT18 */
#define UNO_ENC_LEFT_B D, 4   /* D4 PCINT20 */
#define UNO_ENC_RIGHT_A D, 5  /* D5 PCINT21 */
#define UNO_ENC_RIGHT_B D, 6  /* D6 PCINT22 */
#define UNO_MOTOR_LEFT_PWM B, 3  /* D11 OC2A */
#define UNO_MOTOR_RIGHT_PWM D, 3 /* D3  OC2B */
#define UNO_MOTOR_LEFT_DIR D, 7  /* D7 */
#define UNO_MOTOR_RIGHT_DIR B, 0 /* D8 */
#define UNO_SERVO B, 1       /* D9 OC1A */
#define UNO_SONAR_ECHO C, 0  /* A0 PCINT8: PING))) SIG, or HC-SR04 ECHO */
#define UNO_SONAR_TRIG C, 1  /* A1: HC-SR04 TRIG (unused with a PING))) */
#define UNO_BATTERY_ADC 2    /* A2, through the divider below */

/* ---- The robot (both boards) ------------------------------------------------------------- */
/* 0: a PING))) on the ECHO pin alone (trigger and echo on one wire); 1: an HC-SR04. */
#ifndef BOARD_SONAR_HCSR04
#define BOARD_SONAR_HCSR04 0
#endif
#define BOARD_UART_BAUD 115200uL
/* The wheel speed at 100 % PWM: the motor command is open loop, PWM = speed / this. */
#define BOARD_WHEEL_FULL_SPEED_MRAD_S 8000L
/* Battery divider: the millivolts at the battery for a full-scale (1023) ADC reading against
 * AVcc = 5 V; a 10k/20k divider gives 15000. */
#define BOARD_BATTERY_FULL_SCALE_MV 15000uL
/* Servo pulse: centre and the pulse change for 90 degrees (1000..2000 us for -90..+90). */
#define BOARD_SERVO_CENTER_US 1500L
#define BOARD_SERVO_US_PER_90_DEG 500L
/* Echo timing: the speed of sound (mm per 1000 us, round trip halved below), and how long to
 * wait for an echo to start and to end before reporting NO_ECHO. */
#define BOARD_SOUND_MM_PER_MS 343uL
#define BOARD_ECHO_START_TIMEOUT_US 20000uL
#define BOARD_ECHO_LENGTH_TIMEOUT_US 40000uL

/* Geometry and limits reported in HELLO_ACK: the DaNI's nominal values; measure yours (the
 * host's `dani-hil calibrate` finds the true ones). */
#define BOARD_DEVICE_NAME "dani-avr"
#define BOARD_FIRMWARE_VERSION "avr-1"
#define BOARD_TICKS_PER_REV 1440u
#define BOARD_WHEEL_RADIUS_UM 116000uL
#define BOARD_HALF_WHEELBASE_UM 177800uL
#define BOARD_SONAR_MIN_RANGE_MM 20u
#define BOARD_SONAR_MAX_RANGE_MM 3000u
#define BOARD_SONAR_BEAM_WIDTH_CDEG 1500u
#define BOARD_SERVO_LIMIT_CDEG 9000
#define BOARD_SERVO_SLEW_CDEG_S 30000u /* a hobby servo: 60 degrees in 0.2 s */
#define BOARD_MIN_SAMPLE_PERIOD_MS 20u /* PING))): at least 200 us between pings, echo <= 18.5 ms */

/* ---- Selecting the board ----------------------------------------------------------------- */
#if defined(__AVR_ATmega2560__)
#define BOARD(name) MEGA_##name
#elif defined(__AVR_ATmega328P__)
#define BOARD(name) UNO_##name
#elif defined(__AVR__)
#error "no board for this MCU: add its pins to board.h (see PORTING.md)"
#endif

/* A pin's registers and mask, e.g. PORT_OF(BOARD(SERVO)) is PORTB on the Mega. */
#define PIN_PORT_(p, b) PORT##p
#define PIN_DDR_(p, b) DDR##p
#define PIN_IN_(p, b) PIN##p
#define PIN_MASK_(p, b) (1u << (b))
#define PIN_BIT_(p, b) (b)
#define PIN_LETTER_(p, b) (#p[0])
#define PORT_OF(...) PIN_PORT_(__VA_ARGS__)
#define DDR_OF(...) PIN_DDR_(__VA_ARGS__)
#define PINREG_OF(...) PIN_IN_(__VA_ARGS__)
#define MASK_OF(...) PIN_MASK_(__VA_ARGS__)
#define BIT_OF(...) PIN_BIT_(__VA_ARGS__)
#define LETTER_OF(...) PIN_LETTER_(__VA_ARGS__)

#endif /* DANI_AVR_BOARD_H */
