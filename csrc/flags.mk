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
# CRANE_FLOAT32: added for the single-precision build (crane_real = float,
#             csrc/crane_real.h) of every source it has (CRANE_FLOAT32_SRCS of
#             files.mk) and of the generated model: -fsingle-precision-constant
#             (GCC's) makes unsuffixed literals floats, -Wdouble-promotion turns any
#             double arithmetic left into an error. Programs using that library
#             need -DCRANE_FLOAT32 only.
# CRANE_FLOAT32_MODEL: added for the generated model in that build, with
#             -include csrc/crane_model_float32.h (its libm calls in float).
CRANE_WARN := -std=c99 -pedantic -Wall -Wextra -Werror
CRANE_OPT := -O3 -funroll-loops
CRANE_LIB := -fvisibility=hidden
CRANE_FLOAT32 := -DCRANE_FLOAT32 -fsingle-precision-constant -Wdouble-promotion
CRANE_FLOAT32_MODEL := -Dcasadi_real=float
