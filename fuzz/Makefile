# fuzz/Makefile: libFuzzer harnesses (clang, AddressSanitizer + UndefinedBehaviorSanitizer)
# over the C library: crane_hinf_step (fuzz_hinf_step.c), the filter steps
# (fuzz_filters.c: crane_hkf_* and crane_dhkf_*) and the cable limits (fuzz_cables.c:
# crane_project_input). Built from the library's own sources as csrc/Makefile lists
# them (print-lib-srcs), nothing copied.
#
#   make -C fuzz build          build/fuzz/<harness> for every harness (FUZZ_OPT ?= -O1;
#                               the suite's short run builds with -O0, faster to compile)
#   make -C fuzz run            run each harness for FUZZ_SECONDS / (number of
#                               harnesses) s from the committed corpus/<harness>/;
#                               new inputs go to build/fuzz/corpus-<harness>/, a crash
#                               to build/fuzz/crash-*; every harness runs, and the run
#                               fails at the end if any of them found something
#   make -C fuzz seeds          rewrite corpus/ from make_seeds.py (commit the diff)
#   make fuzz (top level)       build + run, FUZZ_SECONDS ?= 600 in total
#
# Needs clang with libFuzzer and the sanitizer runtimes (Debian: apt-get install clang,
# whose recommended libclang-rt-14-dev holds them; with --no-install-recommends add
# libclang-rt-14-dev, else the link fails on libclang_rt.asan). CLANG overrides the compiler.

CLANG ?= clang
FUZZ_SECONDS ?= 600
PYTHON ?= python3
BUILD ?= ../build/fuzz
HARNESSES := fuzz_hinf_step fuzz_filters fuzz_cables
LIB_SRCS := $(shell $(MAKE) -s --no-print-directory -C ../csrc print-lib-srcs)
LIB_INCS := $(addprefix -I,$(sort $(dir $(LIB_SRCS))))
SAN := -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=undefined
FUZZ_OPT ?= -O1
FUZZ_CFLAGS := -std=c99 -g $(FUZZ_OPT) -Wall -Wextra -Werror $(SAN) $(LIB_INCS) -I.
# the library's objects, compiled once for every harness
LIB_OBJS := $(addprefix $(BUILD)/obj/,$(notdir $(LIB_SRCS:.c=.o)))
PER_HARNESS := $(shell expr $(FUZZ_SECONDS) / $(words $(HARNESSES)))

.PHONY: build run seeds clean

build: $(addprefix $(BUILD)/,$(HARNESSES))

$(BUILD)/obj:
	mkdir -p $(BUILD)/obj

vpath %.c $(sort $(dir $(LIB_SRCS)))
$(BUILD)/obj/%.o: %.c $(wildcard $(addsuffix *.h,$(sort $(dir $(LIB_SRCS))))) | $(BUILD)/obj
	$(CLANG) $(FUZZ_CFLAGS) -c $< -o $@

$(BUILD)/%: %.c fuzz_common.h $(LIB_OBJS)
	$(CLANG) $(FUZZ_CFLAGS) $< $(LIB_OBJS) -lm -o $@

run: build
	@failed=""; for h in $(HARNESSES); do \
		mkdir -p $(BUILD)/corpus-$$h; \
		echo "== $$h: $(PER_HARNESS) s"; \
		$(BUILD)/$$h -max_total_time=$(PER_HARNESS) -timeout=10 -rss_limit_mb=1024 \
			-print_final_stats=1 -artifact_prefix=$(BUILD)/ \
			$(BUILD)/corpus-$$h corpus/$$h || failed="$$failed $$h"; \
	done; \
	if [ -n "$$failed" ]; then echo "fuzz: FAILED:$$failed (inputs in $(BUILD)/crash-*)"; exit 1; fi; \
	echo "fuzz: every harness ran clean"

seeds:
	$(PYTHON) make_seeds.py

clean:
	rm -rf $(BUILD)
