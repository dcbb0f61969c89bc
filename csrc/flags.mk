# The one place for the C library's compile flags. csrc/Makefile includes this
# file; crane_ctrl/cbuild.py (the Python backend's on-demand build) reads the two
# assignments below, so keep each on one line in the form `NAME := flags`.
#
# CRANE_WARN: the language standard and warnings; strict on purpose.
# CRANE_OPT:  optimisation; -O3 -funroll-loops gives about 25 % faster control
#             steps than -O2 on x86-64 (measured with `make bench`).
# CRANE_LIB:  for the library's own objects only (not for programs using it):
#             export only the CRANE_API functions of the headers (crane_version.h);
#             the generated model and every helper stay internal.
CRANE_WARN := -std=c99 -pedantic -Wall -Wextra -Werror
CRANE_OPT := -O3 -funroll-loops
CRANE_LIB := -fvisibility=hidden
