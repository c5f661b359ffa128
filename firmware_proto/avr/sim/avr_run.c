/* Run an AVR program under simavr with UART0 wired to files: the C tests on the real
 * instruction set (16-bit int, 8-bit registers).
 *
 *   avr_run [-m MCU] [-f HZ] [-t SECONDS] [-s] PROGRAM.elf [INPUT...]
 *
 * The INPUT files are fed into UART0 one after the other (as fast as the simulated UART takes
 * them, flow-controlled by its XON/XOFF signals), followed by one ASCII EOT. What the program
 * writes to UART0 goes to stdout. The program ends by writing its exit status to GPIOR1 and
 * sleeping with interrupts off (avr/test_shim.c); avr_run exits with that status, or 3 when the
 * program crashed or ran past -t SECONDS of simulated time (default 120).
 *
 * -s paints the RAM above the program's data with a pattern before it starts and reports on
 * stderr how deep the stack reached (the lowest byte that is no longer the pattern).
 */
#include <errno.h>
#include <fcntl.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "avr_uart.h"
#include "sim_avr.h"
#include "sim_elf.h"

#include "avr_stack.h"

#define EOT 0x04
#define GPIOR1_ADDR 0x4Au /* data-space address of GPIOR1 (I/O 0x2A) on the ATmega328P and ATmega2560 */

typedef struct runner {
    avr_t *avr;
    avr_irq_t *uart_in;
    char **inputs;
    int n_inputs;
    int next_input;
    FILE *current;
    int eot_sent;
    int xon;
    int exit_status;
    int exited;
} runner_t;

static int next_byte(runner_t *r)
{
    while (r->current != NULL || r->next_input < r->n_inputs) {
        int c;
        if (r->current == NULL) {
            const char *path = r->inputs[r->next_input++];
            r->current = fopen(path, "rb");
            if (r->current == NULL) {
                fprintf(stderr, "avr_run: error: cannot open %s: %s\n", path, strerror(errno));
                exit(2);
            }
        }
        c = fgetc(r->current);
        if (c != EOF) {
            return c;
        }
        fclose(r->current);
        r->current = NULL;
    }
    if (!r->eot_sent) {
        r->eot_sent = 1;
        return EOT;
    }
    return -1;
}

/* The UART's input FIFO has room: fill it until it says XOFF. */
static void feed(runner_t *r)
{
    while (r->xon) {
        int c = next_byte(r);
        if (c < 0) {
            return;
        }
        avr_raise_irq(r->uart_in, (uint32_t)c);
    }
}

static void on_xon(avr_irq_t *irq, uint32_t value, void *param)
{
    runner_t *r = param;
    (void)irq;
    (void)value;
    r->xon = 1;
    feed(r);
}

static void on_xoff(avr_irq_t *irq, uint32_t value, void *param)
{
    runner_t *r = param;
    (void)irq;
    (void)value;
    r->xon = 0;
}

static void on_output(avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    (void)param;
    putchar((int)(value & 0xFFu));
}

static void on_exit_status(avr_t *avr, avr_io_addr_t addr, uint8_t v, void *param)
{
    runner_t *r = param;
    (void)avr;
    (void)addr;
    r->exit_status = v;
    r->exited = 1;
}

/* Tests run as fast as the host allows: no pacing to wall-clock time while the AVR sleeps. */
static void no_sleep(avr_t *avr, avr_cycle_count_t how_long)
{
    (void)avr;
    (void)how_long;
}

/* simavr reports what it loads on stdout, which carries the program's output: while it loads,
 * stdout goes nowhere (its errors go to stderr). */
static int stdout_off(void)
{
    int saved;
    int null = open("/dev/null", O_WRONLY);
    fflush(stdout);
    saved = dup(STDOUT_FILENO);
    dup2(null, STDOUT_FILENO);
    close(null);
    return saved;
}

static void stdout_back(int saved)
{
    fflush(stdout);
    dup2(saved, STDOUT_FILENO);
    close(saved);
}

static void usage(void)
{
    fprintf(stderr, "usage: avr_run [-m MCU] [-f HZ] [-t SECONDS] [-s] PROGRAM.elf [INPUT...]\n");
    exit(2);
}

int main(int argc, char **argv)
{
    const char *mcu = "atmega2560";
    unsigned long hz = 16000000ul;
    double timeout_s = 120.0;
    int paint = 0;
    int opt;
    elf_firmware_t fw;
    runner_t r;
    uint32_t flags = 0;
    avr_stack_t stack;
    int state;
    int saved_stdout;

    while ((opt = getopt(argc, argv, "m:f:t:s")) != -1) {
        switch (opt) {
        case 'm': mcu = optarg; break;
        case 'f': hz = strtoul(optarg, NULL, 10); break;
        case 't': timeout_s = strtod(optarg, NULL); break;
        case 's': paint = 1; break;
        default: usage();
        }
    }
    if (optind >= argc || hz == 0 || timeout_s <= 0) {
        usage();
    }
    memset(&fw, 0, sizeof fw);
    memset(&r, 0, sizeof r);
    saved_stdout = stdout_off();
    if (elf_read_firmware(argv[optind], &fw) != 0) {
        fprintf(stderr, "avr_run: error: cannot read %s\n", argv[optind]);
        return 2;
    }
    r.avr = avr_make_mcu_by_name(mcu);
    if (r.avr == NULL) {
        fprintf(stderr, "avr_run: error: simavr does not know the MCU %s\n", mcu);
        return 2;
    }
    avr_init(r.avr);
    r.avr->frequency = (uint32_t)hz;
    r.avr->log = LOG_ERROR;
    r.avr->sleep = no_sleep;
    avr_load_firmware(r.avr, &fw);
    stdout_back(saved_stdout);
    if (paint) {
        avr_stack_paint(r.avr, &stack, argv[optind]);
    }
    r.inputs = argv + optind + 1;
    r.n_inputs = argc - optind - 1;

    /* Binary-safe and fast: no line-buffered console copy, no sleeping in UART status polls. */
    avr_ioctl(r.avr, AVR_IOCTL_UART_SET_FLAGS('0'), &flags);
    r.uart_in = avr_io_getirq(r.avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT);
    avr_irq_register_notify(avr_io_getirq(r.avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT),
                            on_output, &r);
    avr_irq_register_notify(avr_io_getirq(r.avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XON),
                            on_xon, &r);
    avr_irq_register_notify(avr_io_getirq(r.avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XOFF),
                            on_xoff, &r);
    avr_register_io_write(r.avr, GPIOR1_ADDR, on_exit_status, &r);

    state = cpu_Running;
    while (state != cpu_Done && state != cpu_Crashed) {
        state = avr_run(r.avr);
        if ((double)r.avr->cycle / (double)hz > timeout_s) {
            break;
        }
    }
    fflush(stdout);
    if (paint) {
        avr_stack_report(r.avr, &stack, stderr);
    }
    if (!r.exited) {
        fprintf(stderr, "avr_run: error: %s after %.3f s of simulated time (pc 0x%05x)\n",
                state == cpu_Crashed ? "the program crashed" : "no exit status",
                (double)r.avr->cycle / (double)hz, (unsigned)r.avr->pc);
        return 3;
    }
    return r.exit_status;
}
