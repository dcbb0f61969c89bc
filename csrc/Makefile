# csrc/Makefile: the C control-step, filter-step (6-state and offset-free 8-state) and
# closed-loop library (hand-written csrc/*.c plus the generated model
# generated/c/crane_model.c), built into ../build/. Needs only make, a C99
# compiler and a POSIX shell (no Python); CMakeLists.txt at the top is the other route.
#
#   make -C csrc lib           build/libcranehinf.a and build/libcranehinf.so
#                              (libcranehinf.so.VERSION, SONAME libcranehinf.so.ABI)
#   make -C csrc example       build and run examples/closed_loop.c (prints the trajectory)
#   make -C csrc amalgamation  build/amalgamation/crane_hinf_amalgamated.{c,h}: the whole
#                              library as one C file and one header (firmware builds)
#   make -C csrc install PREFIX=/opt/x   headers, libraries and crane-hinf.pc
#   make -C csrc abi-symbols   rewrite abi/libcranehinf.symbols from the built library
#   make -C csrc print-lib-srcs  the library's sources (absolute paths)
#   make -C csrc clean         remove the C build products
#   FLOAT32=1                  (with lib, install, example, clean) the single-precision library
#                              libcranehinf_f32 in $(BUILD)/float32: crane_real = float,
#                              flags.mk's CRANE_FLOAT32 flags (GCC), without the
#                              double-only files (files.mk's CRANE_DOUBLE_ONLY); its
#                              crane-hinf.pc carries -DCRANE_FLOAT32
#
# The flags live in flags.mk and the file lists in files.mk (both shared with the
# Python backend's build, CMake and the amalgamation).
# Override OPT or CC as needed. The version and the ABI number come from
# crane_version.h.

include flags.mk
include files.mk
CC ?= gcc
OPT ?= $(CRANE_OPT)
BUILD ?= ../build
GEN := ../generated/c
WARN := $(CRANE_WARN)
CFLAGS_ALL := $(WARN) $(OPT) -fPIC -I. -I$(GEN) $(CFLAGS)
LDLIBS := -lm
PREFIX ?= /usr/local
LIBDIR ?= $(PREFIX)/lib
INCLUDEDIR ?= $(PREFIX)/include

# the library: double, or with FLOAT32=1 single precision (crane_real = float)
empty :=
ifeq ($(FLOAT32),1)
LIBNAME := cranehinf_f32
OBJDIR := $(BUILD)/float32
REAL := $(CRANE_FLOAT32)
MODEL_REAL := $(CRANE_FLOAT32_MODEL) $(addprefix -include ,$(CRANE_FLOAT32_HDRS))
PC_CFLAGS := $(empty) -DCRANE_FLOAT32
DROP := $(CRANE_DOUBLE_ONLY)
else
LIBNAME := cranehinf
OBJDIR := $(BUILD)
REAL :=
MODEL_REAL :=
PC_CFLAGS :=
DROP :=
endif

VERSION := $(shell awk '/^\#define CRANE_HINF_VERSION_(MAJOR|MINOR|PATCH) /{printf "%s%s", s, $$3; s = "."}' crane_version.h)
ABI := $(shell awk '/^\#define CRANE_HINF_ABI_VERSION /{print $$3}' crane_version.h)
SONAME := lib$(LIBNAME).so.$(ABI)

# the installed (public) headers and the sources: files.mk, the one list
PUBLIC_HDRS := $(filter-out $(DROP),$(CRANE_PUBLIC_HDRS))
HDRS := $(CRANE_PUBLIC_HDRS) $(CRANE_INTERNAL_HDRS) $(GEN)/crane_model.h
# the library's sources (fuzz/Makefile reads them with `make -s -C csrc print-lib-srcs`)
LIB_SRCS := $(GEN)/crane_model.c $(filter-out $(DROP),$(CRANE_LIB_SRCS))
OBJS := $(patsubst %.c,$(OBJDIR)/%.o,$(notdir $(LIB_SRCS)))
LIB_A := $(OBJDIR)/lib$(LIBNAME).a
LIB_SO := $(OBJDIR)/lib$(LIBNAME).so

.PHONY: lib example amalgamation install abi-symbols clean print-lib-srcs

lib: $(LIB_A) $(LIB_SO)

# absolute paths of LIB_SRCS (their folders are the include folders)
print-lib-srcs:
	@echo $(abspath $(LIB_SRCS))

$(sort $(BUILD) $(OBJDIR)):
	mkdir -p $@

# the library's own objects: CRANE_LIB (-fvisibility=hidden) exports only CRANE_API
$(OBJDIR)/crane_model.o: $(GEN)/crane_model.c $(GEN)/crane_model.h | $(OBJDIR)
	$(CC) $(CFLAGS_ALL) $(CRANE_LIB) $(REAL) $(MODEL_REAL) -c $< -o $@

$(OBJDIR)/%.o: %.c $(HDRS) | $(OBJDIR)
	$(CC) $(CFLAGS_ALL) $(CRANE_LIB) $(REAL) -c $< -o $@

# The static archive holds one relocatable object whose hidden symbols are made
# local, so it exports the same CRANE_API list as the shared library (the
# generated model's crane_f, crane_g, ... cannot clash with a user's names).
OBJCOPY ?= objcopy
$(OBJDIR)/$(LIBNAME)_all.o: $(OBJS)
	$(CC) -r -nostdlib -o $@ $(OBJS)
	$(OBJCOPY) --localize-hidden $@

$(LIB_A): $(OBJDIR)/$(LIBNAME)_all.o
	rm -f $@
	ar rcs $@ $(OBJDIR)/$(LIBNAME)_all.o

$(LIB_SO).$(VERSION): $(OBJS)
	$(CC) -shared -Wl,-soname,$(SONAME) -o $@ $(OBJS) $(LDLIBS)

$(LIB_SO): $(LIB_SO).$(VERSION)
	ln -sf lib$(LIBNAME).so.$(VERSION) $(OBJDIR)/$(SONAME)
	ln -sf lib$(LIBNAME).so.$(VERSION) $@

# the example also drives the generated plant model (crane_rk4_step), which the
# library keeps internal: it links the objects, not the shared library (with
# FLOAT32=1 the whole loop runs in float: the example sees the library's crane_real)
$(OBJDIR)/closed_loop: ../examples/closed_loop.c $(OBJS) $(HDRS)
	$(CC) $(CFLAGS_ALL) $(if $(REAL),-DCRANE_FLOAT32 $(CRANE_FLOAT32_MODEL)) \
	    ../examples/closed_loop.c $(OBJS) $(LDLIBS) -o $@

example: $(OBJDIR)/closed_loop
	$(OBJDIR)/closed_loop

AMALG := $(BUILD)/amalgamation
$(AMALG)/crane_hinf_amalgamated.c: ../cmake/amalgamate.sh files.mk $(HDRS) $(LIB_SRCS)
	sh ../cmake/amalgamate.sh . $(GEN) $(AMALG)

amalgamation: $(AMALG)/crane_hinf_amalgamated.c

install: lib
	mkdir -p $(DESTDIR)$(LIBDIR)/pkgconfig $(DESTDIR)$(INCLUDEDIR)
	cp $(PUBLIC_HDRS) $(DESTDIR)$(INCLUDEDIR)/
	cp $(LIB_A) $(LIB_SO).$(VERSION) $(DESTDIR)$(LIBDIR)/
	ln -sf lib$(LIBNAME).so.$(VERSION) $(DESTDIR)$(LIBDIR)/$(SONAME)
	ln -sf lib$(LIBNAME).so.$(VERSION) $(DESTDIR)$(LIBDIR)/lib$(LIBNAME).so
	sed -e 's|@PC_PREFIX@|$(PREFIX)|' -e 's|@PC_LIBDIR@|$(LIBDIR)|' \
	    -e 's|@PC_INCLUDEDIR@|$(INCLUDEDIR)|' -e 's|@PC_VERSION@|$(VERSION)|' \
	    -e 's|@PC_LIBNAME@|$(LIBNAME)|' -e 's|@PC_CFLAGS@|$(PC_CFLAGS)|' \
	    ../cmake/crane-hinf.pc.in > $(DESTDIR)$(LIBDIR)/pkgconfig/crane-hinf.pc

ifeq ($(FLOAT32),1)
abi-symbols:
	@echo "make $@ writes the double library's ABI list; drop FLOAT32=1" >&2; exit 1
else
abi-symbols: $(LIB_SO)
	{ sed -n '/^#/p' abi/libcranehinf.symbols; \
	  nm -D --defined-only $(LIB_SO) | awk '{print $$3}' | LC_ALL=C sort; \
	} > abi/libcranehinf.symbols.tmp
	mv abi/libcranehinf.symbols.tmp abi/libcranehinf.symbols
endif

clean:
	rm -f $(OBJS) $(OBJDIR)/$(LIBNAME)_all.o $(LIB_A) $(LIB_SO)* $(OBJDIR)/closed_loop
	rm -rf $(AMALG)
