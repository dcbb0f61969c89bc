# CMake toolchain file: the C library for a Cortex-M4F (bare metal, GCC's Arm
# Embedded toolchain, Debian's gcc-arm-none-eabi):
#
#   cmake -S . -B build/m4 -DCMAKE_TOOLCHAIN_FILE=cmake/arm-none-eabi-cortex-m4.cmake
#   cmake --build build/m4 && cmake --install build/m4 --prefix /opt/crane-hinf-m4
#
# builds libcranehinf.a only (no shared libraries there; no host examples). The
# flags are the firmware check's (tests/firmware.py TARGETS): Thumb-2, the
# single-precision FPU (doubles in software). For a Cortex-M7 use
# -mcpu=cortex-m7 -mfpu=fpv5-d16. The single-precision library for the M4F's FPU:
# add -DCRANE_HINF_FLOAT32=ON (libcranehinf_f32; docs/c-library.md, "Single precision").
set(CMAKE_SYSTEM_NAME Generic)
set(CMAKE_SYSTEM_PROCESSOR arm)
set(CMAKE_C_COMPILER arm-none-eabi-gcc)
# try_compile checks build a static library: there is no startup code to link a program
set(CMAKE_TRY_COMPILE_TARGET_TYPE STATIC_LIBRARY)
set(CMAKE_C_FLAGS_INIT "-mcpu=cortex-m4 -mthumb -mfloat-abi=hard -mfpu=fpv4-sp-d16")
