# Portable C codec of the dani-hil protocol. `make test` builds and runs the C tests.
.PHONY: all test clean
all:
test:
	@echo "firmware_proto: no C codec yet"
clean:
	rm -rf build
