/* dani-hil reference firmware: the hardware abstraction layer (C99).
 *
 * The firmware core (dani_fw.h) touches hardware only through this table of functions, which
 * the board fills in once and keeps alive for the firmware's whole life. A board is an MCU
 * (timers, UART, PWM, encoder inputs, servo PWM, PING))) input capture) or a simulator (the
 * mock device runs the core through ctypes with these functions implemented by its physics,
 * sonar and servo models: firmware in the loop, as ArduPilot's SITL does).
 *
 * Units are the wire's: microseconds, mrad/s, encoder ticks, centidegrees, millimetres,
 * millivolts. Every function gets `user`, the board's own pointer. None is called from an
 * interrupt by the core: they all run from dani_fw_poll() in the main loop. The UART is not in
 * this table: the board's UART interrupts (or its main loop) move bytes through the core's
 * rings with dani_fw_rx_push() and dani_fw_tx_pop().
 *
 * Build option DANI_FW_SIM (0 by default; the mock builds with 1): simulator-only members
 * (the true pose for TRUTH_POSE). A board build never has them.
 */
#ifndef DANI_HAL_H
#define DANI_HAL_H

#include <stdint.h>

#ifndef DANI_FW_SIM
#define DANI_FW_SIM 0
#endif

/* Bits of dani_hal_t.drive_state(). */
#define DANI_HAL_CONTACT 0x01u /* the body touches an obstacle (bumper, stall detection) */
#define DANI_HAL_MOVING 0x02u  /* a wheel is driven or still turning */

/* dani_hal_t.sonar_read() results. */
#define DANI_HAL_SONAR_PENDING 0u /* the ping's echo window is still open */
#define DANI_HAL_SONAR_READY 1u   /* *range_mm and *status hold the reading */

typedef struct dani_hal {
    void *user; /* passed to every function below */

    /* Free-running device clock in microseconds; wraps every 2^32 us (71.6 min). */
    uint32_t (*micros)(void *user);

    /* Wheel angular velocity set-points, already clamped to MAX_WHEEL_SPEED_MRAD_S.
     * (0, 0) means brake: STOP, ESTOP, the failsafe and MOTOR_CMD(0, 0) all send it. */
    void (*set_wheels)(void *user, int16_t left_mrad_s, int16_t right_mrad_s);

    /* Cumulative encoder counts (wrapping i32). */
    void (*read_encoders)(void *user, int32_t *left_ticks, int32_t *right_ticks);

    /* DANI_HAL_CONTACT | DANI_HAL_MOVING. */
    uint8_t (*drive_state)(void *user);

    /* Battery voltage in millivolts. */
    uint16_t (*battery_mv)(void *user);

    /* Command the sonar servo to an angle (it slews at dani_fw_config_t.servo_slew_cdeg_s). */
    void (*servo_command)(void *user, int16_t angle_cdeg);

    /* Start one sonar ping now; then sonar_read() returns DANI_HAL_SONAR_PENDING until the
     * echo came back or the listen window closed, and DANI_HAL_SONAR_READY once with the
     * reading (status: DANI_SONAR_STATUS_OK, _NO_ECHO or _OUT_OF_RANGE). */
    void (*sonar_start)(void *user);
    uint8_t (*sonar_read)(void *user, uint16_t *range_mm, uint8_t *status);

    /* Optional (may be NULL): bytes were queued in the TX ring while it was empty; a board
     * enables its UART's data-register-empty interrupt here. */
    void (*tx_ready)(void *user);

#if DANI_FW_SIM
    /* Simulator only: the true pose of the robot's reference point for TRUTH_POSE. */
    void (*truth_pose)(void *user, int32_t *x_um, int32_t *y_um, int32_t *yaw_urad);
#endif
} dani_hal_t;

#endif /* DANI_HAL_H */
