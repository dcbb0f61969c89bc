# csrc/Makefile: the C control-step, filter-step (6-state and offset-free 8-state) and
# closed-loop library (hand-written csrc/*.c plus the generated model
# generated/c/crane_model.c), built into ../build/.
#
#   make -C csrc lib       build/libcranehinf.a and build/libcranehinf.so
#   make -C csrc example   build and run examples/closed_loop.c (prints the trajectory)
#   make -C csrc clean     remove the C build products
#
# The flags live in flags.mk (shared with the Python backend's build). Override
# OPT or CC as needed.

include flags.mk
CC ?= gcc
OPT ?= $(CRANE_OPT)
BUILD ?= ../build
GEN := ../generated/c
WARN := $(CRANE_WARN)
CFLAGS_ALL := $(WARN) $(OPT) -fPIC -I. -I$(GEN) $(CFLAGS)
LDLIBS := -lm

HDRS := crane_hinf.h crane_hkf.h crane_dhkf.h crane_kf_core.h crane_sim.h \
	$(GEN)/crane_model.h
OBJS := $(BUILD)/crane_model.o $(BUILD)/crane_hinf.o $(BUILD)/crane_hkf.o \
	$(BUILD)/crane_dhkf.o $(BUILD)/crane_sim.o

.PHONY: lib example clean

lib: $(BUILD)/libcranehinf.a $(BUILD)/libcranehinf.so

$(BUILD):
	mkdir -p $(BUILD)

$(BUILD)/crane_model.o: $(GEN)/crane_model.c $(GEN)/crane_model.h | $(BUILD)
	$(CC) $(CFLAGS_ALL) -c $< -o $@

$(BUILD)/crane_hinf.o: crane_hinf.c $(HDRS) | $(BUILD)
	$(CC) $(CFLAGS_ALL) -c $< -o $@

$(BUILD)/crane_hkf.o: crane_hkf.c $(HDRS) | $(BUILD)
	$(CC) $(CFLAGS_ALL) -c $< -o $@

$(BUILD)/crane_dhkf.o: crane_dhkf.c $(HDRS) | $(BUILD)
	$(CC) $(CFLAGS_ALL) -c $< -o $@

$(BUILD)/crane_sim.o: crane_sim.c $(HDRS) | $(BUILD)
	$(CC) $(CFLAGS_ALL) -c $< -o $@

$(BUILD)/libcranehinf.a: $(OBJS)
	rm -f $@
	ar rcs $@ $(OBJS)

$(BUILD)/libcranehinf.so: $(OBJS)
	$(CC) -shared -o $@ $(OBJS) $(LDLIBS)

$(BUILD)/closed_loop: ../examples/closed_loop.c $(BUILD)/libcranehinf.a $(HDRS)
	$(CC) $(CFLAGS_ALL) ../examples/closed_loop.c $(BUILD)/libcranehinf.a $(LDLIBS) -o $@

example: $(BUILD)/closed_loop
	$(BUILD)/closed_loop

clean:
	rm -f $(OBJS) $(BUILD)/libcranehinf.a $(BUILD)/libcranehinf.so $(BUILD)/closed_loop
