/* main() of the C tests when they run on a simulated AVR (simavr, see sim/avr_run.c).
 *
 * The test file is compiled with -Dmain=dani_test_main and linked with this file. Its stdin,
 * stdout and stderr are UART0 (polled: the tests need no interrupts); the runner feeds the
 * vector files into the UART and ends them with ASCII EOT, read here as end of file. The exit
 * status goes to the runner through GPIOR1, then the CPU sleeps with interrupts off, which
 * ends the simulation.
 */
#include <avr/interrupt.h>
#include <avr/io.h>
#include <avr/sleep.h>
#include <stdio.h>

#define TEST_EOT 0x04

int dani_test_main(int argc, char **argv);

static int uart_put(char c, FILE *stream)
{
    (void)stream;
    while (!(UCSR0A & _BV(UDRE0))) {
    }
    UDR0 = (uint8_t)c;
    return 0;
}

static int uart_get(FILE *stream)
{
    uint8_t c;
    (void)stream;
    while (!(UCSR0A & _BV(RXC0))) {
    }
    c = UDR0;
    return c == TEST_EOT ? _FDEV_EOF : c;
}

static FILE uart_stream = FDEV_SETUP_STREAM(uart_put, uart_get, _FDEV_SETUP_RW);

int main(void)
{
    static char name[] = "avr";
    static char from_stdin[] = "-";
    char *argv[] = {name, from_stdin, NULL};
    int status;
    /* 1 Mbaud at 16 MHz (U2X, UBRR 1): the simulated UART paces bytes by its baud rate. */
    UCSR0A = _BV(U2X0);
    UBRR0 = 1;
    UCSR0C = _BV(UCSZ01) | _BV(UCSZ00);
    UCSR0B = _BV(RXEN0) | _BV(TXEN0);
    stdin = stdout = stderr = &uart_stream;
    status = dani_test_main(2, argv);
    /* simavr hands every byte written to UDR0 to the runner at once: nothing to drain */
    GPIOR1 = (uint8_t)status;
    cli();
    sleep_enable();
    sleep_cpu();
    for (;;) {
    }
}
