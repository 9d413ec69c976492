# The betafit firmware study on a Cortex-M4F under QEMU (mps2-an386).
#
#   make -C examples_c/firmware run      # build the thumb library + firmware, run it under QEMU
#   make -C examples_c/firmware size     # flash / static RAM of the linked ELF
#   make -C examples_c/firmware symbols  # what the library needs from outside itself
#   make -C examples_c/firmware host     # the same study built for the host (for comparison)
#   make -C examples_c/firmware smoke-run  # toolchain check without the library
#   make -C examples_c/firmware rust-run   # rust-firmware/ (a Rust firmware with its own
#                                          # panic handler, depending on the core) under QEMU
#
# `make -C examples_c firmware-run` forwards here. Tools: see .ci/install-firmware-tools.

ROOT := $(abspath $(dir $(lastword $(MAKEFILE_LIST)))/../..)
FW := $(ROOT)/examples_c/firmware
CARGO ?= cargo
TARGET_DIR ?= $(ROOT)/target
BUILD ?= $(TARGET_DIR)/firmware
THUMB := thumbv7em-none-eabihf
RUST_LIB := $(TARGET_DIR)/$(THUMB)/release/libbetafit_ffi.a
HOST_LIB := $(TARGET_DIR)/release/libbetafit_ffi.a

ARM_CC ?= arm-none-eabi-gcc
ARM_SIZE ?= arm-none-eabi-size
ARM_NM ?= arm-none-eabi-nm
HOST_CC ?= cc
QEMU ?= qemu-system-arm
# Seconds QEMU may run before the run counts as failed.
TIMEOUT ?= 150

ARCH := -mcpu=cortex-m4 -mthumb -mfloat-abi=hard -mfpu=fpv4-sp-d16
CWARN := -std=c11 -Wall -Wextra -Werror -pedantic
# No FMA contraction, so that the C arithmetic rounds alike on both machines.
COMMON := $(CWARN) -O2 -g -ffp-contract=off -I$(ROOT)/include -I$(FW)
FW_CFLAGS := $(ARCH) $(COMMON) -ffunction-sections -fdata-sections -fno-common
# -nostdlib: no newlib, no crt0. What the library or the firmware would need
# from newlib (malloc, printf, ...) is then a link error; libgcc stays
# available to the C code, and `make symbols` shows what the library takes.
FW_LDFLAGS := $(ARCH) -nostdlib -T $(FW)/mps2_an386.ld -Wl,--gc-sections \
	-Wl,--no-warn-rwx-segments -Wl,-z,noexecstack

STUDY_SRC := $(FW)/study.c $(FW)/study_data.c $(FW)/out.c $(FW)/fwmath.c
FW_SRC := $(FW)/startup.c $(STUDY_SRC)
HEADERS := $(wildcard $(FW)/*.h) $(wildcard $(ROOT)/include/*.h)

ELF := $(BUILD)/firmware.elf
MAP := $(BUILD)/firmware.map
HOST_BIN := $(BUILD)/study-host
QEMU_RUN = timeout $(TIMEOUT) $(QEMU) -machine mps2-an386 -cpu cortex-m4 -nographic \
	-semihosting-config enable=on,target=native -kernel

.PHONY: all run size symbols host host-run smoke smoke-run rust-thumb rust-host clean \
	rust-firmware-thumb rust rust-run

all: $(ELF)

# Always ask cargo: it knows whether the library is up to date. `cargo rustc
# --crate-type staticlib` rather than `cargo build`: built alone, the
# staticlib gets the full effect of LTO (flash 91 960 bytes instead of
# 109 612 when rustc builds rlib, staticlib and cdylib in one run).
RUST_STATICLIB = $(CARGO) rustc --release --lib --crate-type staticlib \
	--manifest-path $(ROOT)/ffi/Cargo.toml --target-dir $(TARGET_DIR)

rust-thumb:
	$(RUST_STATICLIB) --target $(THUMB)

rust-host:
	$(RUST_STATICLIB)

$(BUILD):
	mkdir -p $@

$(ELF): rust-thumb $(FW_SRC) $(HEADERS) $(FW)/mps2_an386.ld | $(BUILD)
	$(ARM_CC) $(FW_CFLAGS) $(FW_LDFLAGS) -Wl,-Map=$(MAP) -Wl,--cref -Wl,--no-demangle \
		$(FW_SRC) $(RUST_LIB) -lgcc -o $@

# Semihosting output goes to QEMU's stderr; the exit status is the firmware's.
run: $(ELF)
	$(QEMU_RUN) $(ELF) </dev/null 2>&1

size: $(ELF)
	$(ARM_SIZE) -A $(ELF)
	$(ARM_SIZE) $(ELF)

symbols: $(ELF)
	@sh $(FW)/library-symbols.sh $(MAP)

$(HOST_BIN): rust-host $(STUDY_SRC) $(FW)/host.c $(HEADERS) | $(BUILD)
	$(HOST_CC) $(COMMON) $(STUDY_SRC) $(FW)/host.c $(HOST_LIB) -lm -lpthread -ldl -o $@

host: $(HOST_BIN)

host-run: $(HOST_BIN)
	$(HOST_BIN)

$(BUILD)/smoke.elf: $(FW)/startup.c $(FW)/smoke.c $(FW)/out.c $(FW)/*.h $(FW)/mps2_an386.ld | $(BUILD)
	$(ARM_CC) $(FW_CFLAGS) $(FW_LDFLAGS) $(FW)/startup.c $(FW)/smoke.c $(FW)/out.c -lgcc -o $@

smoke: $(BUILD)/smoke.elf

smoke-run: $(BUILD)/smoke.elf
	$(QEMU_RUN) $(BUILD)/smoke.elf </dev/null 2>&1

# A Rust firmware: the staticlib of rust-firmware/ defines main() and its own
# panic handler and depends on the core crate (default features off); the C
# startup code and the semihosting output are the same as the study's.
RUST_FW_LIB := $(TARGET_DIR)/$(THUMB)/release/libbetafit_rust_firmware.a
RUST_FW_ELF := $(BUILD)/rust-firmware.elf

rust-firmware-thumb:
	$(CARGO) build --release -p betafit-rust-firmware --target $(THUMB) \
		--manifest-path $(ROOT)/Cargo.toml --target-dir $(TARGET_DIR)

$(RUST_FW_ELF): rust-firmware-thumb $(FW)/startup.c $(FW)/out.c $(FW)/*.h $(FW)/mps2_an386.ld | $(BUILD)
	$(ARM_CC) $(FW_CFLAGS) $(FW_LDFLAGS) $(FW)/startup.c $(FW)/out.c $(RUST_FW_LIB) -lgcc -o $@

rust: $(RUST_FW_ELF)

rust-run: $(RUST_FW_ELF)
	$(QEMU_RUN) $(RUST_FW_ELF) </dev/null 2>&1

clean:
	rm -rf $(BUILD)
