# Build the fingertip sketch with Debian's arduino-mk:  make            (hex + elf in build-nano-atmega328/)
# Flash it (old-bootloader clones: BOARD_SUB = atmega328old):  make upload MONITOR_PORT=/dev/ttyUSB0
# A different build dir:  make OBJDIR=/tmp/fingertips-build
TARGET       = bricard_fingertips
BOARD_TAG    = nano
BOARD_SUB    = atmega328
ARDUINO_LIBS =
# Debian's avr-gcc 5.4 does not define DECIMAL_DIG in C++ mode; the core's WString.cpp needs it.
CPPFLAGS    += -DDECIMAL_DIG=__DECIMAL_DIG__
include /usr/share/arduino/Arduino.mk
