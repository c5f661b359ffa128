# Portable C codec of the dani-hil protocol.
#   make              build/dani_proto_cli (decode/encode like `python -m dani_hil.protocol`)
#                     and build/libdani_proto.so (for the Python ctypes tests)
#   make test         C tests under -fsanitize=address,undefined, then a short fuzz run
#                     when clang with libFuzzer is available (FUZZ_SECONDS, default 10)
#   make fuzz         the fuzzer for FUZZ_SECONDS (scripts/fuzz_proto wraps this)
#   make bench        build/bench_decoder (python -m scripts.bench protocol runs it)
#   make avr          the AVR builds (avr-gcc, -Os): the firmware for the Arduino Mega 2560 and
#                     Uno/Nano (build/avr/dani_fw_MCU.elf/.hex) and the C tests for a simulated
#                     ATmega2560, with flash and RAM use printed
#   make avr-test     those tests on the real instruction set under simavr (part of `make test`
#                     when avr-gcc and libsimavr are installed; scripts/ensure_tools installs them)
#   make firmware     build/libdani_fw_sim.so: the firmware core (firmware/) with the
#                     simulator's extras, which the mock device loads (--firmware c)
CC ?= cc
CLANG ?= clang
STRICT = -std=c99 -Wall -Wextra -Werror -pedantic -Wshadow -Wstrict-prototypes
SAN = -fsanitize=address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer
BUILD = build
FUZZ_SECONDS ?= 10
NOFLOAT := $(shell echo 'int x;' | $(CC) -mgeneral-regs-only -x c -c -o /dev/null - 2>/dev/null && echo -mgeneral-regs-only)

CODEC = c/dani_proto.c
HOST = c/dani_json.c c/dani_msgs_table.c
HEADERS = c/dani_proto.h c/dani_msgs.h c/dani_msgs_table.h c/dani_json.h
FW = firmware/dani_fw.c
FW_HEADERS = firmware/dani_fw.h firmware/dani_hal.h c/dani_proto.h c/dani_msgs.h
FW_INC = -Ic -Ifirmware

.PHONY: all bench test fuzz fuzz-build clean firmware avr avr-test avr-robot
all: $(BUILD)/dani_proto_cli $(BUILD)/libdani_proto.so $(BUILD)/libdani_fw_sim.so

firmware: $(BUILD)/libdani_fw_sim.so

$(BUILD):
	mkdir -p $(BUILD)

$(BUILD)/dani_proto_cli: c/dani_proto_cli.c $(CODEC) $(HOST) $(HEADERS) | $(BUILD)
	$(CC) $(STRICT) -O2 -o $@ c/dani_proto_cli.c $(CODEC) $(HOST)

$(BUILD)/libdani_proto.so: $(CODEC) $(HEADERS) | $(BUILD)
	$(CC) $(STRICT) -O2 -fPIC -shared -o $@ $(CODEC)

$(BUILD)/test_dani_proto: c/test_dani_proto.c $(CODEC) $(HOST) $(HEADERS) | $(BUILD)
	$(CC) $(STRICT) -O1 -g $(SAN) -o $@ c/test_dani_proto.c $(CODEC) $(HOST)

$(BUILD)/bench_decoder: c/bench_decoder.c $(CODEC) $(HEADERS) | $(BUILD)
	$(CC) $(STRICT) -O2 -o $@ c/bench_decoder.c $(CODEC)

# Replaced atomically: a running mock keeps the library it loaded.
$(BUILD)/libdani_fw_sim.so: $(FW) $(CODEC) $(FW_HEADERS) | $(BUILD)
	$(CC) $(STRICT) -O2 -fPIC -shared -DDANI_FW_SIM=1 $(FW_INC) -o $@.$$$$.tmp $(FW) $(CODEC) \
		&& mv -f $@.$$$$.tmp $@

$(BUILD)/test_dani_fw_board: firmware/test_dani_fw.c $(FW) $(CODEC) $(FW_HEADERS) | $(BUILD)
	$(CC) $(STRICT) -O1 -g $(SAN) -DDANI_FW_SIM=0 $(FW_INC) -o $@ firmware/test_dani_fw.c $(FW) $(CODEC)

$(BUILD)/test_dani_fw_sim: firmware/test_dani_fw.c $(FW) $(CODEC) $(FW_HEADERS) | $(BUILD)
	$(CC) $(STRICT) -O1 -g $(SAN) -DDANI_FW_SIM=1 $(FW_INC) -o $@ firmware/test_dani_fw.c $(FW) $(CODEC)

# The firmware core as a board builds it: freestanding, and with no floating-point register
# (x86-64 -mgeneral-regs-only refuses any float or double).
$(BUILD)/dani_fw.o: $(FW) $(FW_HEADERS) | $(BUILD)
	$(CC) $(STRICT) -Os -ffreestanding $(NOFLOAT) $(FW_INC) -c -o $@ $(FW)

# The codec alone, as firmware would build it: no stdio, no malloc.
$(BUILD)/dani_proto.o: $(CODEC) $(HEADERS) | $(BUILD)
	$(CC) $(STRICT) -Os -ffreestanding -c -o $@ $(CODEC)

test: all $(BUILD)/test_dani_proto $(BUILD)/dani_proto.o $(BUILD)/test_dani_fw_board \
		$(BUILD)/test_dani_fw_sim $(BUILD)/dani_fw.o
	$(BUILD)/test_dani_proto vectors
	$(BUILD)/test_dani_fw_board
	$(BUILD)/test_dani_fw_sim
	@for o in $(BUILD)/dani_proto.o $(BUILD)/dani_fw.o; do \
		if nm $$o | grep -E ' U (malloc|free|printf|fprintf|puts|fwrite|calloc)' ; then \
			echo "$$o must not use malloc or stdio"; exit 1; fi; \
		if nm $$o | grep -E ' [BbDdCG] ' ; then \
			echo "$$o must not have mutable globals"; exit 1; fi; \
	done
	@if $(AVR_READY); then $(MAKE) -s avr-test; \
	else echo "firmware_proto: avr-gcc/avr-libc/libsimavr not installed, AVR tests skipped (scripts/ensure_tools)"; fi
	@if $(BUILD)/fuzz_decoder -help=1 >/dev/null 2>&1 || $(MAKE) -s fuzz-build >/dev/null 2>&1; then \
		$(MAKE) -s fuzz FUZZ_SECONDS=$(FUZZ_SECONDS); \
	else echo "firmware_proto: clang/libFuzzer not available, fuzz run skipped"; fi

bench: $(BUILD)/bench_decoder

fuzz-build: $(BUILD)/fuzz_decoder

$(BUILD)/fuzz_decoder: c/fuzz_decoder.c $(CODEC) $(HOST) $(HEADERS) | $(BUILD)
	$(CLANG) -std=c99 -Wall -Wextra -Werror -g -O1 -fsanitize=fuzzer,address,undefined \
		-o $@ c/fuzz_decoder.c $(CODEC) $(HOST)

fuzz: $(BUILD)/fuzz_decoder
	mkdir -p $(BUILD)/corpus
	$(BUILD)/fuzz_decoder -max_total_time=$(FUZZ_SECONDS) -max_len=512 -print_final_stats=0 \
		-close_fd_mask=1 -artifact_prefix=$(BUILD)/ $(BUILD)/corpus vectors/seeds 2>$(BUILD)/fuzz.log \
		|| { tail -40 $(BUILD)/fuzz.log; exit 1; }
	@grep -E '^#[0-9]+.*DONE' $(BUILD)/fuzz.log | tail -1 || true

# ---- AVR: the same C on an 8-bit MCU (16-bit int), run under simavr --------------------------
AVR_CC ?= avr-gcc
AVR_SIZE ?= avr-size
AVR_BUILD = $(BUILD)/avr
AVR_F_CPU = 16000000
AVR_STRICT = -std=c99 -Os -Wall -Wextra -Werror -pedantic -Wshadow -Wstrict-prototypes \
	-DF_CPU=$(AVR_F_CPU)UL -ffunction-sections -fdata-sections
AVR_LD = -Wl,--gc-sections
AVR_TEST_MCU = atmega2560
# The JSON parser of the tests within 8 KB of RAM: HELLO_ACK's 14 fields, LOG's 48-byte text in hex.
AVR_TEST_DEFS = -DDANI_JSON_MAX_FIELDS=14 -DDANI_JSON_FIELD_TEXT=100 -DDANI_JSON_NAME_MAX=24
# The runner links libsimavr; its headers are not warning-clean, hence -isystem.
SIM_CFLAGS = -std=gnu99 -O2 -Wall -Wextra -Werror -isystem /usr/include/simavr -isystem /usr/include/simavr/parts
SIM_LIBS = -lsimavr
AVR_READY = command -v $(AVR_CC) >/dev/null 2>&1 && test -f /usr/include/simavr/sim_avr.h
# One line per program: flash (.text + .data) and static RAM (.data + .bss + .noinit).
# $(2) $(3): a budget, flash and static RAM; the build fails beyond it.
AVR_PRINT_SIZE = $(AVR_SIZE) -A $@ | awk -v name=$(notdir $@) -v mcu=$(1) -v fmax=$(or $(2),0) \
	-v rmax=$(or $(3),0) \
	'$$1==".text"||$$1==".data"{f+=$$2} $$1==".data"||$$1==".bss"||$$1==".noinit"{r+=$$2} \
	END{printf "%-30s %-11s flash %6d B  RAM %5d B static\n", name, mcu, f, r; \
	if ((fmax && f > fmax) || (rmax && r > rmax)) { \
	printf "%s: over the budget of %d B flash, %d B static RAM\n", name, fmax, rmax; exit 1 }}'
# Every board must fit the Uno: 32 KB of flash, and 2 KB of RAM with room for the stack (the
# deepest measured under simavr is 480 B: scripts/avr_robot --stack, tests/test_avr_robot.py).
AVR_FLASH_BUDGET = 32768
AVR_STACK_RESERVE = 600
AVR_STATIC_RAM_BUDGET = $(shell echo $$((2048 - $(AVR_STACK_RESERVE))))

$(AVR_BUILD):
	mkdir -p $(AVR_BUILD)

$(AVR_BUILD)/test_dani_proto.elf: c/test_dani_proto.c avr/test_shim.c $(CODEC) $(HOST) $(HEADERS) | $(AVR_BUILD)
	$(AVR_CC) -mmcu=$(AVR_TEST_MCU) $(AVR_STRICT) -Dmain=dani_test_main -c -o $(@:.elf=.o) c/test_dani_proto.c
	$(AVR_CC) -mmcu=$(AVR_TEST_MCU) $(AVR_STRICT) $(AVR_TEST_DEFS) $(AVR_LD) -o $@ $(@:.elf=.o) avr/test_shim.c \
		$(CODEC) $(HOST)
	@$(call AVR_PRINT_SIZE,$(AVR_TEST_MCU))

# The firmware core's tests as a board builds the core (DANI_FW_SIM=0).
$(AVR_BUILD)/test_dani_fw.elf: firmware/test_dani_fw.c avr/test_shim.c $(FW) $(CODEC) $(FW_HEADERS) | $(AVR_BUILD)
	$(AVR_CC) -mmcu=$(AVR_TEST_MCU) $(AVR_STRICT) -DDANI_FW_SIM=0 $(FW_INC) -Dmain=dani_test_main \
		-c -o $(@:.elf=.o) firmware/test_dani_fw.c
	$(AVR_CC) -mmcu=$(AVR_TEST_MCU) $(AVR_STRICT) -DDANI_FW_SIM=0 $(FW_INC) $(AVR_LD) -o $@ $(@:.elf=.o) \
		avr/test_shim.c $(FW) $(CODEC)
	@$(call AVR_PRINT_SIZE,$(AVR_TEST_MCU))

$(BUILD)/avr_run: avr/sim/avr_run.c avr/sim/avr_stack.c avr/sim/avr_stack.h | $(BUILD)
	$(CC) $(SIM_CFLAGS) -Iavr/sim -o $@ avr/sim/avr_run.c avr/sim/avr_stack.c $(SIM_LIBS)

# The firmware for each board: the core, the codec and the AVR HAL.
AVR_BOARDS = atmega2560 atmega328p
AVR_FW_SRC = avr/main.c avr/hal_avr.c $(FW) $(CODEC)
AVR_FW_HEADERS = avr/board.h avr/hal_avr.h $(FW_HEADERS)
AVR_FW_INC = -Iavr $(FW_INC)

$(AVR_BUILD)/dani_fw_%.elf: $(AVR_FW_SRC) $(AVR_FW_HEADERS) | $(AVR_BUILD)
	$(AVR_CC) -mmcu=$* $(AVR_STRICT) $(AVR_FW_INC) $(AVR_LD) -o $@ $(AVR_FW_SRC)
	@$(call AVR_PRINT_SIZE,$*,$(AVR_FLASH_BUDGET),$(AVR_STATIC_RAM_BUDGET)) || { rm -f $@; exit 1; }

# The same with an HC-SR04 (TRIG and ECHO pins) instead of a PING))) (one pin).
$(AVR_BUILD)/dani_fw_%_hcsr04.elf: $(AVR_FW_SRC) $(AVR_FW_HEADERS) | $(AVR_BUILD)
	$(AVR_CC) -mmcu=$* $(AVR_STRICT) -DBOARD_SONAR_HCSR04=1 $(AVR_FW_INC) $(AVR_LD) -o $@ $(AVR_FW_SRC)
	@$(call AVR_PRINT_SIZE,$*,$(AVR_FLASH_BUDGET),$(AVR_STATIC_RAM_BUDGET)) || { rm -f $@; exit 1; }

$(AVR_BUILD)/dani_fw_%.hex: $(AVR_BUILD)/dani_fw_%.elf
	avr-objcopy -O ihex -R .eeprom $< $@

# The simulated robot around the firmware (scripts/avr_robot runs it).
$(BUILD)/avr_robot: avr/sim/avr_robot.c avr/sim/avr_stack.c avr/sim/avr_stack.h avr/board.h | $(BUILD)
	$(CC) $(SIM_CFLAGS) -Iavr/sim -Iavr -o $@ avr/sim/avr_robot.c avr/sim/avr_stack.c \
		-lsimavrparts $(SIM_LIBS) -lpthread -lutil

avr-robot: $(AVR_BUILD)/dani_fw_atmega2560.elf $(AVR_BUILD)/dani_fw_atmega328p.elf $(BUILD)/avr_robot

avr: $(AVR_BUILD)/test_dani_proto.elf $(AVR_BUILD)/test_dani_fw.elf $(foreach b,$(AVR_BOARDS),$(AVR_BUILD)/dani_fw_$(b).elf $(AVR_BUILD)/dani_fw_$(b).hex)

avr-test: avr $(BUILD)/avr_run
	$(BUILD)/avr_run -m $(AVR_TEST_MCU) -s $(AVR_BUILD)/test_dani_proto.elf \
		vectors/messages.vec vectors/hostile.vec
	$(BUILD)/avr_run -m $(AVR_TEST_MCU) -s $(AVR_BUILD)/test_dani_fw.elf

clean:
	rm -rf $(BUILD)
