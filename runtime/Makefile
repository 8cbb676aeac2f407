# Plain-make host build of the compasscal runtime (same flags as the tests). PYTHON must have compasscal installed:
#   make -C runtime PYTHON=../.venv/bin/python            -> build/libcompasscal_rt.a, build/cc_runner
#   make -C runtime PYTHON=../.venv/bin/python arduino    -> src/cc_coefficients.c for Arduino / PlatformIO
#       (WMM2025 only; ARDUINO_IGRF_FROM=2020 adds IGRF-14 from that epoch, ~1.4 KB of flash per 5 years)
PYTHON ?= python3
CC ?= gcc
CFLAGS ?= -O2
WARN = -std=c99 -Wall -Wextra -Werror -pedantic -Wdouble-promotion
IGRF_FROM ?= 2015
SRC = src/cc_apply.c src/cc_heading.c src/cc_geomag.c src/cc_calib.c src/cc_solve.c src/cc_judge.c src/cc_buffer.c \
      src/cc_noise.c src/cc_lines.c
BUILD = build
OBJ = $(SRC:src/%.c=$(BUILD)/%.o) $(BUILD)/cc_coefficients.o

all: $(BUILD)/libcompasscal_rt.a $(BUILD)/cc_runner

$(BUILD)/cc_coefficients.c: tools/gen_coefficients.py
	@mkdir -p $(BUILD)
	$(PYTHON) tools/gen_coefficients.py -o $@ --igrf-from $(IGRF_FROM)

$(BUILD)/%.o: src/%.c src/compasscal_rt.h src/cc_noise.h src/cc_buffer.h src/cc_fit.h
	@mkdir -p $(BUILD)
	$(CC) $(WARN) $(CFLAGS) -Isrc -c $< -o $@

$(BUILD)/cc_coefficients.o: $(BUILD)/cc_coefficients.c src/compasscal_rt.h
	$(CC) $(WARN) $(CFLAGS) -Isrc -c $< -o $@

$(BUILD)/libcompasscal_rt.a: $(OBJ)
	$(AR) rcs $@ $^

$(BUILD)/cc_runner: test/runner.c $(BUILD)/libcompasscal_rt.a
	$(CC) $(WARN) $(CFLAGS) -DCC_RUNNER_IGRF -Isrc $< $(BUILD)/libcompasscal_rt.a -lm -o $@

arduino:
	$(PYTHON) tools/gen_coefficients.py -o src/cc_coefficients.c $(if $(ARDUINO_IGRF_FROM),--igrf-from $(ARDUINO_IGRF_FROM))

clean:
	rm -rf $(BUILD)

.PHONY: all arduino clean
