# The load-cell DAQ firmware (ATmega328P, Arduino Uno) and its simavr test bench.
#   make            -> $(BUILD)/loadcell.elf, .hex (what avrdude flashes)
#   make harness    -> $(BUILD)/simavr-harness (the image in simavr with an ADS1220 model)
#   make flash PORT=/dev/ttyACM0
# The top-level `make firmware` calls this. BUILD may be any directory (tests use a cache).
BUILD     ?= build
MCU       ?= atmega328p
F_CPU     ?= 16000000UL
BAUD      ?= 230400UL
DEVICE_ID ?= LC-0001
FW_VERSION = 1.0.0
FW_BUILD  ?= $(shell git describe --always --dirty 2>/dev/null || echo unknown)
PORT      ?= /dev/ttyACM0

AVR_CC    ?= avr-gcc
AVR_OBJCOPY ?= avr-objcopy
AVR_SIZE  ?= avr-size
AVR_CFLAGS = -mmcu=$(MCU) -DF_CPU=$(F_CPU) -DBAUD=$(BAUD) -DFW_VERSION='"$(FW_VERSION)"' \
             -DFW_BUILD='"$(FW_BUILD)"' -DDEVICE_ID='"$(DEVICE_ID)"' \
             -Os -std=gnu99 -Wall -Wextra -Werror -ffunction-sections -fdata-sections
SIMAVR_CFLAGS ?= -I/usr/include/simavr
SIMAVR_LIBS   ?= -lsimavr

.PHONY: all harness flash clean

all: $(BUILD)/loadcell.hex

$(BUILD)/loadcell.elf: loadcell.c Makefile
	@mkdir -p $(BUILD)
	$(AVR_CC) $(AVR_CFLAGS) -Wl,--gc-sections -o $@ loadcell.c
	$(AVR_SIZE) $@

$(BUILD)/loadcell.hex: $(BUILD)/loadcell.elf
	$(AVR_OBJCOPY) -O ihex -R .eeprom $< $@

harness: $(BUILD)/simavr-harness

$(BUILD)/simavr-harness: simavr_harness.c Makefile
	@mkdir -p $(BUILD)
	$(CC) -O2 -Wall -Wextra -Werror -std=gnu99 $(SIMAVR_CFLAGS) -o $@ simavr_harness.c $(SIMAVR_LIBS) -lm

# The Uno's bootloader (optiboot) takes the image over the USB serial port at 115200 baud.
flash: $(BUILD)/loadcell.hex
	avrdude -p m328p -c arduino -P $(PORT) -b 115200 -D -U flash:w:$<:i

clean:
	rm -rf $(BUILD)
