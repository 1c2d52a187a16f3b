# hqsym as the Crazyflie's out-of-tree controller (the layout of the firmware's
# examples/app_out_of_tree_controller). From this folder:
#   make sources CRAZYFLIE_FIRMWARE_DIR=/path/to/crazyflie-firmware   # copy hqsym's C into src/
#   make CRAZYFLIE_FIRMWARE_DIR=/path/to/crazyflie-firmware           # build the firmware
#   make cload                                                       # flash over the radio
# HQSYM_GENERATED_DIR is the folder `hqsym generate` wrote (default: hqsym's generated/).
CRAZYFLIE_FIRMWARE_DIR ?= $(error set CRAZYFLIE_FIRMWARE_DIR to your crazyflie-firmware checkout)
CRAZYFLIE_BASE := $(CRAZYFLIE_FIRMWARE_DIR)
HQSYM_ROOT ?= $(abspath $(PWD)/../../../..)
HQSYM_GENERATED_DIR ?= $(HQSYM_ROOT)/generated
ADAPTER := $(HQSYM_ROOT)/c_runtime/integrations/crazyflie

OOT_CONFIG := $(PWD)/app-config
# hqsym's float32 runtime; -fno-fast-math and -ffp-contract=off keep the law as generated (the
# validation itself checks bit patterns and does not depend on them)
EXTRA_CFLAGS += -DHQSYM_FLOAT32 -I$(PWD)/src -I$(PWD)/src/hqsym -fno-fast-math -ffp-contract=off

.PHONY: sources
sources:
	cp $(ADAPTER)/hqsym_crazyflie.h $(ADAPTER)/hqsym_crazyflie.c $(ADAPTER)/controller_hqsym.c src/
	cp $(HQSYM_GENERATED_DIR)/hqsym_runtime.h $(HQSYM_GENERATED_DIR)/hqsym_runtime.c \
	   $(HQSYM_GENERATED_DIR)/hqsym_layout.h $(HQSYM_GENERATED_DIR)/hqsym_generated_f32.h \
	   $(HQSYM_GENERATED_DIR)/hqsym_control_law_f32.c \
	   $(HQSYM_GENERATED_DIR)/hqsym_params_valid_f32.c src/hqsym/

include $(CRAZYFLIE_BASE)/tools/make/oot.mk
