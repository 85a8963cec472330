# vitac-hw reading-board firmware (ATmega328P, Arduino Nano) and its simulated board.
#
#   make                  firmware ELF + HEX for 2 Mbaud, size report, fails if it does not fit
#   make BAUD=1000000     the same at 1 Mbaud
#   make sim              the simavr board harness (firmware/sim)
#   make arduino          refresh the Arduino IDE sketch folder copies
#   make CFLAGS_EXTRA=-DBUG_EARLY_MUX BUILD=build/bug   a deliberately broken build, for the harness tests

MCU := atmega328p
F_CPU := 16000000UL
BAUD ?= 2000000
BUILD ?= build/baud$(BAUD)
CFLAGS_EXTRA ?=
# ATmega328P: 32 KiB flash minus the 2 KiB Nano bootloader (30 KiB for the sketch), 2 KiB SRAM;
# RAM_MAX leaves 256 bytes for the stack.
FLASH_MAX := 30720
RAM_MAX := 1792

AVR_CC := avr-gcc
AVR_CFLAGS := -mmcu=$(MCU) -DF_CPU=$(F_CPU) -DBAUD=$(BAUD)UL -Os -std=gnu11 -Wall -Wextra -Werror \
	-ffunction-sections -fdata-sections -Iinclude -Isrc $(CFLAGS_EXTRA)
SRC := src/firmware.c src/adc_isr.S src/proto.c src/crc16.c src/pack.c
HDR := $(wildcard src/*.h) include/pins.h

SIM_CC ?= cc
SIM_CFLAGS := -O2 -std=gnu11 -Wall -Wextra -Werror -Iinclude -I/usr/include/simavr
SIM_LIBS := -lsimavrparts -lsimavr -lelf -lm -lpthread -lutil

.PHONY: all sim arduino clean
all: $(BUILD)/vitac_hw.hex

$(BUILD)/vitac_hw.elf: $(SRC) $(HDR) Makefile
	@mkdir -p $(BUILD)
	$(AVR_CC) $(AVR_CFLAGS) -Wl,--gc-sections -o $@ $(SRC)
	@avr-size -A $@ | awk -v fmax=$(FLASH_MAX) -v rmax=$(RAM_MAX) -v elf=$@ ' \
		$$1==".text"{t=$$2} $$1==".data"{d=$$2} $$1==".bss"{b=$$2} $$1==".noinit"{n=$$2} \
		END{flash=t+d; ram=d+b+n; \
		printf "%s: flash %d / %d bytes, RAM %d / %d bytes\n", elf, flash, fmax, ram, rmax; \
		if (flash>fmax || ram>rmax) {print "error: firmware does not fit the ATmega328P with the bootloader"; exit 1}}' \
		|| (rm -f $@; exit 1)

$(BUILD)/vitac_hw.hex: $(BUILD)/vitac_hw.elf
	avr-objcopy -O ihex -R .eeprom $< $@

sim: build/sim/vitac_board

build/sim/vitac_board: sim/vitac_board.c include/pins.h Makefile
	@mkdir -p build/sim
	$(SIM_CC) $(SIM_CFLAGS) -o $@ sim/vitac_board.c $(SIM_LIBS)

# The Arduino IDE compiles every .c file in the sketch folder and needs no Makefile; the
# copies are kept identical to src/ and include/ (tests/test_firmware_host.py checks it).
arduino:
	cp $(SRC) $(HDR) arduino/vitac_hw/

clean:
	rm -rf build
