# Firmware in the loop: the simavr harness and a copy of the sketch's build, both in build/.
#   make               build/nano_sim (the harness) and build/fingertips/bricard_fingertips.elf
#   make harness       only the harness
#   make firmware      only the sketch (arduino-mk, with OBJDIR here: the sketch folder stays clean)
#   make run           the sketch on a pty at real-time speed (prints the JSON line)
# Needs the Debian packages simavr, libsimavr-dev, libelf-dev (and arduino-mk, arduino-core-avr
# for the sketch): the top-level Makefile's setup installs them.

BUILD    ?= build
CC       ?= cc
CFLAGS   ?= -O2 -g
CFLAGS   += -std=gnu11 -Wall -Wextra -Wno-unused-parameter
LDLIBS   += -lsimavr -lelf
SKETCH   := ../bricard_fingertips
ELF      := $(BUILD)/fingertips/bricard_fingertips.elf
SIMAVR_H := /usr/include/simavr/sim_avr.h
ABS_BUILD = $(abspath $(BUILD))

.PHONY: all harness firmware run clean check-deps

all: harness firmware

harness: $(BUILD)/nano_sim

check-deps:
	@test -f $(SIMAVR_H) || { echo "nano_sim needs simavr's headers ($(SIMAVR_H)):" \
	  "apt-get install simavr libsimavr-dev libelf-dev"; exit 1; }
	@test -f /usr/include/libelf.h || test -f /usr/include/gelf.h || { echo "nano_sim needs" \
	  "libelf's headers: apt-get install libelf-dev"; exit 1; }

$(BUILD)/nano_sim: nano_sim.c Makefile | check-deps
	@mkdir -p $(BUILD)
	$(CC) $(CFLAGS) -o $@ nano_sim.c $(LDFLAGS) $(LDLIBS)

# Always delegate: arduino-mk knows when the sketch is up to date.
firmware:
	$(MAKE) -C $(SKETCH) OBJDIR=$(ABS_BUILD)/fingertips

run: all
	./$(BUILD)/nano_sim $(ELF)

clean:
	rm -rf $(BUILD)
