# @PREFIX@ as the Crazyflie's out-of-tree controller (the layout of the firmware's
# examples/app_out_of_tree_controller). From this folder:
#   make sources                                               # copy the design's C into src/
#   make CRAZYFLIE_FIRMWARE_DIR=/path/to/crazyflie-firmware    # build the firmware with it
#   make cload CRAZYFLIE_FIRMWARE_DIR=/path/to/crazyflie-firmware   # flash over the radio
# `make sources` needs no firmware tree. It copies from HQSYM_GENERATED_DIR, the folder
# `hqsym generate --crazyflie` wrote (default: two levels up, where this app folder was rendered;
# set it when you move this folder into your own repository).
THIS_DIR := $(patsubst %/,%,$(dir $(abspath $(lastword $(MAKEFILE_LIST)))))
HQSYM_GENERATED_DIR ?= $(abspath $(THIS_DIR)/../..)
ADAPTER_DIR := $(HQSYM_GENERATED_DIR)/crazyflie
ADAPTER_SOURCES := @PREFIX@_crazyflie.h @PREFIX@_crazyflie.c controller_@PREFIX@.c
RUNTIME_SOURCES := @PREFIX@_runtime.h @PREFIX@_runtime.c @PREFIX@_layout.h \
                   @PREFIX@_generated_f32.h @PREFIX@_control_law_f32.c @PREFIX@_params_valid_f32.c

.PHONY: sources
sources:
	@for f in $(ADAPTER_SOURCES); do test -f "$(ADAPTER_DIR)/$$f" || \
	  { echo "make sources: $(ADAPTER_DIR)/$$f is missing (run hqsym generate --crazyflie, or set HQSYM_GENERATED_DIR)" >&2; exit 2; }; done
	@for f in $(RUNTIME_SOURCES); do test -f "$(HQSYM_GENERATED_DIR)/$$f" || \
	  { echo "make sources: $(HQSYM_GENERATED_DIR)/$$f is missing (run hqsym generate --crazyflie, or set HQSYM_GENERATED_DIR)" >&2; exit 2; }; done
	mkdir -p $(THIS_DIR)/src/@PREFIX@
	cp $(addprefix $(ADAPTER_DIR)/,$(ADAPTER_SOURCES)) $(THIS_DIR)/src/
	cp $(addprefix $(HQSYM_GENERATED_DIR)/,$(RUNTIME_SOURCES)) $(THIS_DIR)/src/@PREFIX@/

# everything else is the firmware's build (it needs CRAZYFLIE_FIRMWARE_DIR)
ifneq ($(MAKECMDGOALS),sources)
CRAZYFLIE_FIRMWARE_DIR ?= $(error set CRAZYFLIE_FIRMWARE_DIR to your crazyflie-firmware checkout)
CRAZYFLIE_BASE := $(CRAZYFLIE_FIRMWARE_DIR)
OOT_CONFIG := $(THIS_DIR)/app-config
# the float32 runtime; -fno-fast-math and -ffp-contract=off keep the law as generated (the
# runtime's checks test bit patterns and do not depend on them)
EXTRA_CFLAGS += -D@UPPER@_FLOAT32 -I$(THIS_DIR)/src -I$(THIS_DIR)/src/@PREFIX@ -fno-fast-math \
                -ffp-contract=off
include $(CRAZYFLIE_BASE)/tools/make/oot.mk
endif
