# Build and run the C programs against the staticlib of betafit-ffi (ffi/).
#
#   make -C examples_c run              # cargo build --release -p betafit-ffi --lib, then build and run all
#   make -C examples_c SANITIZE=1 run   # with AddressSanitizer and UBSan
#
# tests/c_programs.rs drives this Makefile with LIBDIR (a staticlib it built
# itself) and BUILD (an output directory), and checks every program's output.

ROOT     := $(abspath $(dir $(lastword $(MAKEFILE_LIST)))/..)
CARGO    ?= cargo
LIBDIR   ?= $(ROOT)/target/release
BUILD    ?= $(ROOT)/examples_c/build
CC       ?= cc
PYTHON   ?= python3
CFLAGS   ?= -O2
CFLAGS   += -std=c11 -Wall -Wextra -Werror -pedantic -I$(ROOT)/include
# Native libraries the Rust staticlib needs on Linux (cargo rustc -- --print native-static-libs).
LDLIBS   += -lpthread -ldl -lm
LDFLAGS  += -Wl,--gc-sections
ifeq ($(SANITIZE),1)
CFLAGS   += -fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=all
LDFLAGS  += -fsanitize=address,undefined
endif

PROGRAMS := $(BUILD)/quickstart $(BUILD)/firmware_loop $(BUILD)/active_study $(BUILD)/header_check
LIB      := $(LIBDIR)/libbetafit_ffi.a

.PHONY: all lib programs run clean
all: programs

# Only when LIBDIR is the default: the tests pass their own freshly built library.
lib:
	cd $(ROOT) && $(CARGO) build --release -p betafit-ffi --lib

programs: $(PROGRAMS)

$(BUILD)/%: $(ROOT)/examples_c/%.c $(ROOT)/include/betafit.h $(LIB)
	@mkdir -p $(BUILD)
	$(CC) $(CFLAGS) -o $@ $< $(LIB) $(LDFLAGS) $(LDLIBS)

$(LIB):
	cd $(ROOT) && $(CARGO) build --release -p betafit-ffi --lib

run: lib programs
	$(BUILD)/header_check
	$(BUILD)/quickstart 7
	$(BUILD)/firmware_loop
	$(BUILD)/active_study 7
	BETAFIT_LIB=$(LIBDIR)/libbetafit_ffi.so $(PYTHON) $(ROOT)/examples_c/betafit.py 7

clean:
	rm -rf $(BUILD)

# The firmware study on a Cortex-M4F under QEMU: rules in firmware/Makefile
# (make -C examples_c firmware-run | firmware-size | firmware-symbols | firmware-host-run).
FIRMWARE_GOALS := firmware-run firmware-size firmware-symbols firmware-host-run
.PHONY: firmware $(FIRMWARE_GOALS)
firmware:
	$(MAKE) -C $(ROOT)/examples_c/firmware all
$(FIRMWARE_GOALS):
	$(MAKE) -C $(ROOT)/examples_c/firmware $(@:firmware-%=%)
