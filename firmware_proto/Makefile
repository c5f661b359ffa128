# Portable C codec of the dani-hil protocol.
#   make              build/dani_proto_cli (decode/encode like `python -m dani_hil.protocol`)
#                     and build/libdani_proto.so (for the Python ctypes tests)
#   make test         C tests under -fsanitize=address,undefined, then a short fuzz run
#                     when clang with libFuzzer is available (FUZZ_SECONDS, default 10)
#   make fuzz         the fuzzer for FUZZ_SECONDS (scripts/fuzz_proto wraps this)
#   make bench        build/bench_decoder (scripts/bench_protocol.py runs it)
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

.PHONY: all bench test fuzz fuzz-build clean firmware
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

clean:
	rm -rf $(BUILD)
