# @PREFIX@ as the Crazyflie's out-of-tree controller (the layout of the firmware's
# examples/app_out_of_tree_controller). From this folder:
#   make CRAZYFLIE_FIRMWARE_DIR=/path/to/crazyflie-firmware    # build the firmware: build/cf2.elf
#   make cload CRAZYFLIE_FIRMWARE_DIR=/path/to/crazyflie-firmware   # flash it over the radio
#   make sources                                               # only copy the design's C into src/
# The firmware build (the default goal, `make all`) first copies the design's C into src/ when a
# copy is missing or older than the design's file (`make sources`, which needs no firmware
# tree). It copies from HQSYM_GENERATED_DIR, the folder `hqsym generate --crazyflie` wrote
# (default: two levels up, where this app folder was rendered); set it when you move this
# folder into your own repository:
#   make HQSYM_GENERATED_DIR=/path/to/my_controller CRAZYFLIE_FIRMWARE_DIR=...
# The firmware's version step asks git for the firmware's revision. A firmware tree that is not a
# git repository (a copied subset) has none: then, and only when build/build_info.json is
# missing, the build copies the firmware's build_info.json.example there (a git checkout of the
# firmware is left to git).
.DEFAULT_GOAL := all
THIS_DIR := $(patsubst %/,%,$(dir $(abspath $(lastword $(MAKEFILE_LIST)))))
# a leading ~/ is the home folder even when the shell left it (zsh: make VAR=~/x)
home = $(patsubst ~/%,$(HOME)/%,$(1))
HQSYM_GENERATED_DIR ?= $(abspath $(THIS_DIR)/../..)
GENERATED_DIR := $(abspath $(call home,$(HQSYM_GENERATED_DIR)))
ADAPTER_DIR := $(GENERATED_DIR)/crazyflie
ADAPTER_SOURCES := @PREFIX@_crazyflie.h @PREFIX@_crazyflie.c controller_@PREFIX@.c
RUNTIME_SOURCES := @PREFIX@_runtime.h @PREFIX@_runtime.c @PREFIX@_layout.h \
                   @PREFIX@_generated_f32.h @PREFIX@_control_law_f32.c @PREFIX@_params_valid_f32.c
DESIGN_FILES := $(addprefix $(ADAPTER_DIR)/,$(ADAPTER_SOURCES)) \
                $(addprefix $(GENERATED_DIR)/,$(RUNTIME_SOURCES))
ADAPTER_COPIES := $(addprefix $(THIS_DIR)/src/,$(ADAPTER_SOURCES))
RUNTIME_COPIES := $(addprefix $(THIS_DIR)/src/@PREFIX@/,$(RUNTIME_SOURCES))
MISSING := $(firstword $(filter-out $(wildcard $(DESIGN_FILES)),$(DESIGN_FILES)))
ifeq ($(origin HQSYM_GENERATED_DIR),file)
MISSING_WHY := HQSYM_GENERATED_DIR is not set and the default, $(GENERATED_DIR) (two levels up), does not hold the design's C
else
MISSING_WHY := HQSYM_GENERATED_DIR=$(HQSYM_GENERATED_DIR) does not hold the design's C
endif

.PHONY: sources
ifneq ($(MISSING),)
# one line, exit 2: the folder was moved (or not generated) and nothing says where the C is
sources $(ADAPTER_COPIES) $(RUNTIME_COPIES):
	$(error $(MISSING_WHY) (no $(abspath $(MISSING))); set HQSYM_GENERATED_DIR to the folder `hqsym generate --crazyflie` wrote)
else
sources: $(ADAPTER_COPIES) $(RUNTIME_COPIES)
$(ADAPTER_COPIES): $(THIS_DIR)/src/%: $(ADAPTER_DIR)/%
	cp $< $@
$(RUNTIME_COPIES): $(THIS_DIR)/src/@PREFIX@/%: $(GENERATED_DIR)/%
	@mkdir -p $(@D)
	cp $< $@
endif

# everything else is the firmware's build (it needs CRAZYFLIE_FIRMWARE_DIR)
ifneq ($(MAKECMDGOALS),sources)
CRAZYFLIE_FIRMWARE_DIR ?= $(error set CRAZYFLIE_FIRMWARE_DIR to your crazyflie-firmware checkout)
CRAZYFLIE_BASE := $(abspath $(call home,$(CRAZYFLIE_FIRMWARE_DIR)))
ifeq ($(wildcard $(CRAZYFLIE_BASE)/tools/make/oot.mk),)
$(error CRAZYFLIE_FIRMWARE_DIR=$(CRAZYFLIE_FIRMWARE_DIR) is not a crazyflie-firmware checkout (no tools/make/oot.mk))
endif
# this folder, wherever make was started (make -C works too)
OOT := $(THIS_DIR)
OOT_CONFIG := $(THIS_DIR)/app-config
# (the design's flags, -D@UPPER@_FLOAT32 and hqsym's required flags, are in src/Kbuild: they
# apply to hqsym's files only, not to the firmware's)
include $(CRAZYFLIE_BASE)/tools/make/oot.mk

.PHONY: build-info
build-info:
	@if [ ! -f "$(OOT)/build/build_info.json" ] && \
	  ! git -C "$(CRAZYFLIE_BASE)" rev-parse --git-dir >/dev/null 2>&1; then \
	  mkdir -p "$(OOT)/build" && \
	  cp "$(CRAZYFLIE_BASE)/build_info.json.example" "$(OOT)/build/build_info.json" && \
	  echo "$(CRAZYFLIE_BASE) is not a git repository: copied its build_info.json.example to build/build_info.json"; \
	fi
all: sources build-info
endif
