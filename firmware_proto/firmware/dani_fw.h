/* dani-hil reference firmware core: the device side of PROTOCOL.md in portable C99.
 *
 * No malloc, no globals, no stdio, no floating point; correct with a 16-bit int. The caller
 * owns one dani_fw_t (about 650 bytes with the default ring sizes), a dani_fw_config_t and a
 * dani_hal_t (dani_hal.h), all of which must outlive the firmware. The behaviour is that of
 * mock_device/firmware.py, the executable specification; tests compare the two byte for byte.
 *
 * Board main loop:
 *     dani_fw_init(&fw, &config, &hal);
 *     for (;;) dani_fw_poll(&fw);            (or sleep until dani_fw_next_due_us())
 * UART receive interrupt:           dani_fw_rx_push(&fw, UDR0);
 * UART data-register-empty interrupt:
 *     if (!dani_fw_tx_pop(&fw, &byte)) disable this interrupt; else UDR0 = byte;
 *
 * The RX and TX rings are single-producer/single-consumer: the interrupt side only moves its
 * own index, the main loop the other; indices are single bytes (atomic on an 8-bit MCU).
 */
#ifndef DANI_FW_H
#define DANI_FW_H

#include <stddef.h>
#include <stdint.h>

#include "dani_proto.h" /* firmware_proto/c: build with -I firmware_proto/c */
#include "dani_hal.h"

/* Ring sizes in bytes: powers of two, 16..256; each holds one byte less than its size. The RX
 * ring must hold what arrives between two polls; the TX ring a burst of frames (a poll that
 * sends HELLO_ACK and a LOG with the periodic telemetry queues about 250 bytes). */
#ifndef DANI_FW_RX_RING_SIZE
#define DANI_FW_RX_RING_SIZE 128u
#endif
#ifndef DANI_FW_TX_RING_SIZE
#define DANI_FW_TX_RING_SIZE 256u
#endif
#if (DANI_FW_RX_RING_SIZE & (DANI_FW_RX_RING_SIZE - 1u)) || DANI_FW_RX_RING_SIZE < 16u || \
    DANI_FW_RX_RING_SIZE > 256u
#error "DANI_FW_RX_RING_SIZE must be a power of two in 16..256"
#endif
#if (DANI_FW_TX_RING_SIZE & (DANI_FW_TX_RING_SIZE - 1u)) || DANI_FW_TX_RING_SIZE < 16u || \
    DANI_FW_TX_RING_SIZE > 256u
#error "DANI_FW_TX_RING_SIZE must be a power of two in 16..256"
#endif

#define DANI_FW_HEARTBEAT_PERIOD_US 1000000uL
#define DANI_FW_NACK_MIN_INTERVAL_US 200000uL /* at most 5 refused-MOTOR_CMD NACKs per second */
#define DANI_FW_TIME_SYNC_TURNAROUND_US 20uL  /* t3 - t2 of TIME_SYNC_RESPONSE */
#define DANI_FW_MAX_SAMPLE_PERIOD_MS 10000u   /* longest SWEEP_CONFIG.sample_period_ms */
#define DANI_FW_PARAM_COUNT 6u                /* ids 1..6 of messages.toml */

/* Periodic tasks, in the order they run when due at the same microsecond. */
enum dani_fw_task {
    DANI_FW_TASK_ENCODERS = 0,
    DANI_FW_TASK_TRUTH = 1, /* DANI_FW_SIM only; never enabled on a board */
    DANI_FW_TASK_STATUS = 2,
    DANI_FW_TASK_SONAR = 3,
    DANI_FW_TASK_HEARTBEAT = 4,
    DANI_FW_TASKS = 5
};

/* What the board is: identity, geometry, limits and power-up settings (wire units). */
typedef struct dani_fw_config {
    uint8_t device_name[16];     /* NUL-padded, sent in HELLO_ACK */
    uint8_t firmware_version[8]; /* NUL-padded */
    uint16_t ticks_per_rev;
    uint32_t wheel_radius_left_um; /* NOMINAL geometry: calibration finds the true one */
    uint32_t wheel_radius_right_um;
    uint32_t half_wheelbase_um;
    uint16_t sonar_min_range_mm;
    uint16_t sonar_max_range_mm;
    uint16_t sonar_beam_width_cdeg;
    int16_t servo_limit_min_cdeg; /* mechanical range of the servo */
    int16_t servo_limit_max_cdeg;
    uint16_t servo_slew_cdeg_s;       /* > 0; the sweep waits for the servo to settle */
    uint16_t min_sample_period_ms;    /* shortest sonar sample period the PING))) allows */
    int16_t sweep_min_cdeg;           /* the sweep at power-up */
    int16_t sweep_max_cdeg;
    uint16_t sweep_step_cdeg;
    uint16_t sample_period_ms;
    uint16_t failsafe_timeout_ms;     /* FAILSAFE_TIMEOUT_MS at power-up */
#if DANI_FW_SIM
    uint32_t rtf_milli; /* the simulator's real-time factor x1000 (a board reports 1000) */
    uint8_t sim_truth;  /* Capability.SIM_TRUTH: send TRUTH_POSE */
#endif
} dani_fw_config_t;

/* State bits of dani_fw_t.state. */
#define DANI_FW_ARMED 0x01u
#define DANI_FW_ESTOP 0x02u
#define DANI_FW_FAILSAFE 0x04u
#define DANI_FW_WATCHDOG 0x08u
#define DANI_FW_CONTACT 0x10u  /* contact seen at the last poll (for the collision LOG) */
#define DANI_FW_NACKED 0x20u   /* last_nack_us is valid */
#define DANI_FW_SWEEPING 0x40u /* sweeping (else holding the servo at one angle) */
#define DANI_FW_PINGING 0x80u  /* a sonar ping is out, its reading not yet sent */

typedef struct dani_fw {
    const dani_fw_config_t *cfg;
    const dani_hal_t *hal;
    dani_decoder_t decoder;
    volatile uint8_t rx_head; /* written by the RX interrupt */
    volatile uint8_t rx_tail; /* written by the main loop */
    volatile uint8_t tx_head; /* written by the main loop */
    volatile uint8_t tx_tail; /* written by the TX interrupt */
    uint8_t rx_ring[DANI_FW_RX_RING_SIZE];
    uint8_t tx_ring[DANI_FW_TX_RING_SIZE];
    uint8_t state;   /* DANI_FW_ARMED ... */
    uint8_t task_on; /* bit per enum dani_fw_task */
    uint8_t tx_seq;
    int8_t sweep_dir;  /* +1 or -1 */
    uint32_t now_us;   /* device clock at the current poll */
    uint32_t next_us[DANI_FW_TASKS];
    uint32_t last_feed_us; /* last accepted MOTOR_CMD, HEARTBEAT or ARM */
    uint32_t last_nack_us;
    int32_t params[DANI_FW_PARAM_COUNT]; /* by param id - 1 */
    /* sweep and servo */
    int16_t sweep_min_cdeg;
    int16_t sweep_max_cdeg;
    uint16_t sweep_step_cdeg;
    uint16_t sample_period_ms;
    int16_t servo_target_cdeg;
    int16_t servo_from_cdeg;
    uint32_t servo_move_us;   /* when the servo was commanded to servo_target_cdeg */
    uint32_t servo_travel_us; /* how long that move takes at the slew rate */
    uint32_t ping_us;         /* when the pending ping went out */
    int16_t ping_angle_cdeg;  /* the commanded servo angle at that ping */
    /* counters */
    uint32_t tx_frames;   /* frames queued for sending (HEARTBEAT.tx_frames) */
    uint32_t tx_dropped;  /* frames dropped: the TX ring had no room */
    uint32_t rx_overruns; /* bytes lost: the RX ring was full */
} dani_fw_t;

/* Power-up: DISARMED, sweeping from the configured sweep start, timers from the clock now. */
void dani_fw_init(dani_fw_t *fw, const dani_fw_config_t *cfg, const dani_hal_t *hal);

/* Interrupt side. rx_push returns 0 when the ring was full (the byte is lost and counted);
 * tx_pop returns 0 when there is nothing to send. */
uint8_t dani_fw_rx_push(dani_fw_t *fw, uint8_t byte);
uint8_t dani_fw_tx_pop(dani_fw_t *fw, uint8_t *byte);
/* Bulk forms for a DMA-driven UART or a simulator: put up to `len` received bytes (returns how
 * many fitted), take up to `max` bytes to send (returns how many). Same rules as above. */
uint16_t dani_fw_rx_put(dani_fw_t *fw, const uint8_t *data, uint16_t len);
uint16_t dani_fw_tx_take(dani_fw_t *fw, uint8_t *out, uint16_t max);
/* Bytes waiting in the TX ring; free room in the RX ring. */
uint16_t dani_fw_tx_pending(const dani_fw_t *fw);
uint16_t dani_fw_rx_room(const dani_fw_t *fw);

/* Main loop: read the clock, note a new contact, trip the failsafe, run the periodic tasks
 * that are due (in time order), then handle every frame in the RX ring. */
void dani_fw_poll(dani_fw_t *fw);

/* Device time of the next thing the firmware does by itself (a task or the failsafe), for a
 * board that sleeps or a simulator that steps to it. Never earlier than the last poll. */
uint32_t dani_fw_next_due_us(const dani_fw_t *fw);

/* The board's watchdog fired (or its loop fell behind): WATCHDOG is set in the next STATUS. */
void dani_fw_note_watchdog(dani_fw_t *fw);

/* The value in force of parameter `id` (1..DANI_FW_PARAM_COUNT); 0 for an unknown id. */
int32_t dani_fw_param(const dani_fw_t *fw, uint16_t id);

/* STATUS.flags as they are now. */
uint16_t dani_fw_flags(const dani_fw_t *fw);

/* sizeof(dani_fw_t) and sizeof(dani_fw_config_t), for bindings (the mock's ctypes loader)
 * that allocate one or mirror the other. */
size_t dani_fw_sizeof(void);
size_t dani_fw_config_sizeof(void);

#endif /* DANI_FW_H */
