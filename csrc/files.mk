# The C library's files: the one list. csrc/Makefile includes this file;
# CMakeLists.txt, cmake/amalgamate.sh and crane_ctrl/cbuild.py read the
# assignments below, so keep each on one line in the form `NAME := files`
# (names relative to csrc/). The generated model, generated/c/crane_model.c
# and crane_model.h, is built with them and is internal.
#
# CRANE_PUBLIC_HDRS:   the installed headers (make install, CMake, the amalgamation)
# CRANE_INTERNAL_HDRS: headers only the library's sources include
# CRANE_LIB_SRCS:      the library's sources, in build order
# CRANE_FLOAT32_HDRS:  force-included (-include) into the generated model by the
#                      single-precision build (-DCRANE_FLOAT32; CMake's
#                      CRANE_HINF_FLOAT32, benchmarks/float32.py)
# CRANE_DOUBLE_ONLY:   the headers and sources the single-precision build leaves out
#                      (the closed loop in C is double only)
CRANE_PUBLIC_HDRS := crane_version.h crane_real.h crane_hinf.h crane_cables.h crane_hkf.h crane_dhkf.h crane_sim.h crane_abi.h
CRANE_INTERNAL_HDRS := crane_precision.h crane_kf_core.h
CRANE_LIB_SRCS := crane_version.c crane_hinf.c crane_cables.c crane_hkf.c crane_dhkf.c crane_sim.c crane_abi.c
CRANE_FLOAT32_HDRS := crane_model_float32.h
CRANE_DOUBLE_ONLY := crane_sim.h crane_sim.c
