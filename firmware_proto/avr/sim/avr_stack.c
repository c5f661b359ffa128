/* Stack painting under simavr; see avr_stack.h. */
#include "avr_stack.h"

#include <elf.h>
#include <stdlib.h>
#include <string.h>

#define PAINT 0xC5u

/* Value of a symbol in a 32-bit little-endian ELF file, or 0 when absent. */
static uint32_t elf_symbol(const char *path, const char *name)
{
    FILE *f = fopen(path, "rb");
    Elf32_Ehdr eh;
    Elf32_Shdr *sh = NULL;
    uint32_t value = 0;
    unsigned i;
    if (f == NULL) {
        return 0;
    }
    if (fread(&eh, sizeof eh, 1, f) != 1 || memcmp(eh.e_ident, ELFMAG, SELFMAG) != 0 ||
        eh.e_ident[EI_CLASS] != ELFCLASS32 || eh.e_shentsize != sizeof(Elf32_Shdr)) {
        goto done;
    }
    sh = calloc(eh.e_shnum, sizeof *sh);
    if (sh == NULL || fseek(f, (long)eh.e_shoff, SEEK_SET) != 0 ||
        fread(sh, sizeof *sh, eh.e_shnum, f) != eh.e_shnum) {
        goto done;
    }
    for (i = 0; i < eh.e_shnum && value == 0; i++) {
        Elf32_Shdr *strs;
        Elf32_Sym sym;
        uint32_t k;
        if (sh[i].sh_type != SHT_SYMTAB || sh[i].sh_link >= eh.e_shnum) {
            continue;
        }
        strs = &sh[sh[i].sh_link];
        for (k = 0; k < sh[i].sh_size / sizeof sym; k++) {
            char buf[64];
            size_t n;
            if (fseek(f, (long)(sh[i].sh_offset + k * sizeof sym), SEEK_SET) != 0 ||
                fread(&sym, sizeof sym, 1, f) != 1 || sym.st_name >= strs->sh_size ||
                fseek(f, (long)(strs->sh_offset + sym.st_name), SEEK_SET) != 0) {
                break;
            }
            n = fread(buf, 1, sizeof buf - 1, f);
            buf[n] = '\0';
            if (strcmp(buf, name) == 0) {
                value = sym.st_value & 0xFFFFu; /* data addresses carry 0x800000 in AVR ELFs */
                break;
            }
        }
    }
done:
    free(sh);
    fclose(f);
    return value;
}

void avr_stack_paint(avr_t *avr, avr_stack_t *stack, const char *elf_path)
{
    uint32_t a;
    memset(stack, 0, sizeof *stack);
    stack->ram_start = avr->ioend + 1u;
    stack->static_end = elf_symbol(elf_path, "_end");
    if (stack->static_end == 0 || stack->static_end > avr->ramend) {
        fprintf(stderr, "avr_stack: no _end symbol in %s: stack not measured\n", elf_path);
        return;
    }
    for (a = stack->static_end; a <= avr->ramend; a++) {
        avr->data[a] = PAINT;
    }
    stack->painted = 1;
}

uint32_t avr_stack_used(const avr_t *avr, const avr_stack_t *stack)
{
    uint32_t a;
    if (!stack->painted) {
        return 0;
    }
    for (a = stack->static_end; a <= avr->ramend && avr->data[a] == PAINT; a++) {
    }
    return avr->ramend + 1u - a;
}

void avr_stack_report(const avr_t *avr, const avr_stack_t *stack, FILE *out)
{
    uint32_t used = avr_stack_used(avr, stack);
    uint32_t statics = stack->static_end - stack->ram_start;
    if (!stack->painted) {
        return;
    }
    fprintf(out, "%s: RAM %u B static + %u B deepest stack = %u B of %u B\n", avr->mmcu,
            (unsigned)statics, (unsigned)used, (unsigned)(statics + used),
            (unsigned)(avr->ramend + 1u - stack->ram_start));
}
