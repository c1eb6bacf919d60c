# The board firmware (docs/firmware.md): `make` builds both hardware layers,
#   build/sim.elf    hw=sim   for QEMU's netduinoplus2 (wmrtrack emulate --firmware)
#   build/board.elf  hw=board for an STM32F405/F407 board
# plus build/sim-right-backwards.elf (hw=sim with the right motor wired backwards, for
# link-check --torque-test), and prints their sizes. Debian: gcc-arm-none-eabi,
# libnewlib-arm-none-eabi.
CC := arm-none-eabi-gcc
SIZE := arm-none-eabi-size
OBJCOPY := arm-none-eabi-objcopy
ARCH := -mcpu=cortex-m4 -mthumb -mfloat-abi=hard -mfpu=fpv4-sp-d16
CFLAGS := -std=c11 $(ARCH) -O2 -g -Wall -Wextra -Werror -Wshadow -Wdouble-promotion \
	-ffunction-sections -fdata-sections -fno-common
LDFLAGS := $(ARCH) -T src/stm32f405.ld -nostartfiles --specs=nano.specs -Wl,--gc-sections
LDLIBS := -lm
B := build

COMMON := wmr_link.c src/wmr_board.c src/main.c src/startup.c src/hw_common.c
SIM := $(COMMON) src/hw_sim.c
SIM_FLAGS := -DHW_TICK_US=5000u # see src/hw.h
BOARD := $(COMMON) src/hw_board.c src/motor_model.c
HEADERS := $(wildcard *.h src/*.h) src/stm32f405.ld Makefile

all: $(B)/sim.elf $(B)/board.elf $(B)/sim-right-backwards.elf $(B)/board.bin
	@$(SIZE) $(B)/sim.elf $(B)/board.elf

$(B)/sim.elf: $(SIM) $(HEADERS) | $(B)
	$(CC) $(CFLAGS) $(SIM_FLAGS) $(LDFLAGS) -o $@ $(SIM) $(LDLIBS)

$(B)/sim-right-backwards.elf: $(SIM) $(HEADERS) | $(B)
	$(CC) $(CFLAGS) $(SIM_FLAGS) -DWMR_SIM_RIGHT_MOTOR_SIGN=-1 $(LDFLAGS) -o $@ $(SIM) $(LDLIBS)

$(B)/board.elf: $(BOARD) $(HEADERS) | $(B)
	$(CC) $(CFLAGS) $(LDFLAGS) -o $@ $(BOARD) $(LDLIBS)

$(B)/board.bin: $(B)/board.elf
	$(OBJCOPY) -O binary $< $@

$(B):
	mkdir -p $@

clean:
	rm -rf $(B)

.PHONY: all clean
