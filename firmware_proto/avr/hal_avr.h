/* The AVR board's side of dani_hal.h: timers, encoders, motors, servo, sonar, battery. */
#ifndef DANI_HAL_AVR_H
#define DANI_HAL_AVR_H

#include "dani_hal.h"

/* Set up the pins and timers (interrupts stay off until the caller's sei()) and fill `hal`. */
void hal_avr_init(dani_hal_t *hal);

/* The microsecond clock (Timer0): safe with interrupts on or off. */
uint32_t hal_avr_micros(void);

#endif /* DANI_HAL_AVR_H */
