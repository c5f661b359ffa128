/* Stack painting under simavr: the RAM between the end of a program's static data and RAMEND is
 * filled with a pattern before the program runs; afterwards the lowest byte that no longer
 * holds the pattern is as deep as the stack reached (the programs use no heap). */
#ifndef AVR_STACK_H
#define AVR_STACK_H

#include <stdint.h>
#include <stdio.h>

#include "sim_avr.h"

typedef struct avr_stack {
    uint32_t ram_start; /* first data-space address of SRAM */
    uint32_t static_end; /* the program's _end: first byte above .data and .bss */
    int painted;
} avr_stack_t;

/* Paint from the program's _end (read from its ELF symbol table) up to RAMEND. */
void avr_stack_paint(avr_t *avr, avr_stack_t *stack, const char *elf_path);

/* Deepest stack use in bytes so far (0 if nothing was painted). */
uint32_t avr_stack_used(const avr_t *avr, const avr_stack_t *stack);

/* One line: static RAM, stack, their sum and the MCU's SRAM size. */
void avr_stack_report(const avr_t *avr, const avr_stack_t *stack, FILE *out);

#endif /* AVR_STACK_H */
