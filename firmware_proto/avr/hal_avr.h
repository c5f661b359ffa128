/* The AVR board's side of dani_hal.h: timers, encoders, motors, servo, sonar, battery. */
#ifndef DANI_HAL_AVR_H
#define DANI_HAL_AVR_H

#include "dani_hal.h"

/* Set up the pins and timers (interrupts stay off until the caller's sei()) and fill `hal`. */
void hal_avr_init(dani_hal_t *hal);

/* The microsecond clock (Timer0, 4 us ticks): safe with interrupts on or off. */
uint32_t hal_avr_micros(void);

/* Before sleeping until `due_us`: arms Timer0's compare match A when the time falls before
 * the next overflow, so the loop wakes on time rather than up to 1.024 ms late (later times:
 * the overflow wakes the loop, which asks again). Returns 0 when the time has come already
 * (do not sleep). Call with interrupts off. */
uint8_t hal_avr_wake_at(uint32_t due_us);

/* Set by an interrupt that leaves work for the next poll (an echo ended); the main loop
 * clears it before it works out how long it may sleep, and does not sleep when it is set. */
extern volatile uint8_t hal_avr_event;

/* While a ping is out: when sonar_read() gives up waiting for its echo (NO_ECHO). */
uint32_t hal_avr_sonar_deadline(void);

#endif /* DANI_HAL_AVR_H */
