# CMake build of the crane-hinf C library (the Makefile route csrc/Makefile builds
# the same library). Needs only CMake and a C99 compiler; no Python.
#
#   cmake -S . -B build/cmake && cmake --build build/cmake
#   cmake --install build/cmake --prefix /opt/crane-hinf
#
# Installs the public headers, libcranehinf.so.VERSION (SONAME libcranehinf.so.ABI),
# libcranehinf.a, lib/pkgconfig/crane-hinf.pc and the package files for
# find_package(crane_hinf) with the targets crane_hinf::crane_hinf (shared) and
# crane_hinf::crane_hinf_static. The version and ABI number come from
# csrc/crane_version.h, the compile flags from csrc/flags.mk (one place each).
#
# Cross builds for firmware (a toolchain file, e.g. cmake/arm-none-eabi-cortex-m4.cmake):
# where the target platform has no shared libraries (bare metal) only libcranehinf.a
# is built, and crane_hinf::crane_hinf names it; the examples, which run on the host,
# are off by default when cross-compiling (CRANE_HINF_BUILD_SHARED / _EXAMPLES).
#
# Single precision for FPUs such as the Cortex-M4F's (-DCRANE_HINF_FLOAT32=ON, GCC):
# crane_real = float in the control step, the two filters, the cable limits and the
# generated model, with csrc/flags.mk's CRANE_FLOAT32 flags; the closed loop in C
# (double only, CRANE_DOUBLE_ONLY of csrc/files.mk) is left out. The
# library is then libcranehinf_f32 and its targets carry CRANE_FLOAT32 to their users.
cmake_minimum_required(VERSION 3.16)

file(STRINGS "${CMAKE_CURRENT_SOURCE_DIR}/csrc/crane_version.h" _crane_version_lines
     REGEX "^#define CRANE_HINF_(VERSION_MAJOR|VERSION_MINOR|VERSION_PATCH|ABI_VERSION) ")
foreach(_line IN LISTS _crane_version_lines)
  string(REGEX MATCH "^#define CRANE_HINF_([A-Z_]+) ([0-9]+)" _m "${_line}")
  set(CRANE_${CMAKE_MATCH_1} "${CMAKE_MATCH_2}")
endforeach()
if(NOT DEFINED CRANE_VERSION_MAJOR OR NOT DEFINED CRANE_ABI_VERSION)
  message(FATAL_ERROR "csrc/crane_version.h: version macros not found")
endif()

project(crane_hinf
        VERSION ${CRANE_VERSION_MAJOR}.${CRANE_VERSION_MINOR}.${CRANE_VERSION_PATCH}
        DESCRIPTION "Nonlinear H-infinity crane controller (C99, libm only)"
        LANGUAGES C)

include(GNUInstallDirs)
include(CMakePackageConfigHelpers)

# csrc/flags.mk: CRANE_WARN (standard, warnings), CRANE_OPT (used when no
# CMAKE_BUILD_TYPE is given), CRANE_LIB (visibility of the library's objects),
# CRANE_FLOAT32 and CRANE_FLOAT32_MODEL (the single-precision build)
file(STRINGS "${CMAKE_CURRENT_SOURCE_DIR}/csrc/flags.mk" _crane_flag_lines
     REGEX "^CRANE_(WARN|OPT|LIB|FLOAT32|FLOAT32_MODEL) *:=")
foreach(_line IN LISTS _crane_flag_lines)
  string(REGEX MATCH "^CRANE_([A-Z0-9_]+) *:= *(.*)$" _m "${_line}")
  separate_arguments(CRANE_FLAGS_${CMAKE_MATCH_1} UNIX_COMMAND "${CMAKE_MATCH_2}")
endforeach()

# csrc/files.mk: the library's public headers and sources (the one list)
file(STRINGS "${CMAKE_CURRENT_SOURCE_DIR}/csrc/files.mk" _crane_file_lines
     REGEX "^CRANE_(PUBLIC_HDRS|LIB_SRCS|FLOAT32_HDRS|DOUBLE_ONLY) *:=")
foreach(_line IN LISTS _crane_file_lines)
  string(REGEX MATCH "^CRANE_([A-Z0-9_]+) *:= *(.*)$" _m "${_line}")
  separate_arguments(_crane_files UNIX_COMMAND "${CMAKE_MATCH_2}")
  list(TRANSFORM _crane_files PREPEND "csrc/" OUTPUT_VARIABLE CRANE_FILES_${CMAKE_MATCH_1})
endforeach()
if(NOT CRANE_FILES_PUBLIC_HDRS OR NOT CRANE_FILES_LIB_SRCS)
  message(FATAL_ERROR "csrc/files.mk: CRANE_PUBLIC_HDRS / CRANE_LIB_SRCS not found")
endif()
set(CRANE_PUBLIC_HEADERS ${CRANE_FILES_PUBLIC_HDRS})
set(CRANE_SOURCES generated/c/crane_model.c ${CRANE_FILES_LIB_SRCS})

option(CRANE_HINF_FLOAT32 "build the single-precision library libcranehinf_f32" OFF)
set(CRANE_LIB_NAME cranehinf)
if(CRANE_HINF_FLOAT32)
  # -fsingle-precision-constant is GCC's; without it every literal promotes to double
  include(CheckCCompilerFlag)
  check_c_compiler_flag(-fsingle-precision-constant CRANE_HAVE_SINGLE_PRECISION_CONSTANT)
  if(NOT CRANE_HAVE_SINGLE_PRECISION_CONSTANT)
    message(FATAL_ERROR "CRANE_HINF_FLOAT32=ON needs -fsingle-precision-constant (GCC), "
                        "which ${CMAKE_C_COMPILER} (${CMAKE_C_COMPILER_ID}) refuses; use gcc")
  endif()
  list(REMOVE_ITEM CRANE_PUBLIC_HEADERS ${CRANE_FILES_DOUBLE_ONLY})
  list(REMOVE_ITEM CRANE_SOURCES ${CRANE_FILES_DOUBLE_ONLY})
  list(TRANSFORM CRANE_FILES_FLOAT32_HDRS PREPEND "${CMAKE_CURRENT_SOURCE_DIR}/"
       OUTPUT_VARIABLE _crane_forced)
  list(TRANSFORM _crane_forced PREPEND "-include;")
  set_source_files_properties(generated/c/crane_model.c PROPERTIES COMPILE_OPTIONS
                              "${CRANE_FLAGS_FLOAT32_MODEL};${_crane_forced}")
  set(CRANE_LIB_NAME cranehinf_f32)
endif()

# The shared library where the target platform has them (bare-metal toolchains have
# none: CMake would turn SHARED into a second libcranehinf.a, both written at once)
get_property(_crane_shared_ok GLOBAL PROPERTY TARGET_SUPPORTS_SHARED_LIBS)
option(CRANE_HINF_BUILD_SHARED "build the shared library libcranehinf.so too"
       ${_crane_shared_ok})
if(CRANE_HINF_BUILD_SHARED AND NOT _crane_shared_ok)
  message(FATAL_ERROR "CRANE_HINF_BUILD_SHARED=ON, but the target platform "
                      "(${CMAKE_SYSTEM_NAME}) has no shared libraries; set it OFF")
endif()

# one set of objects for both libraries (position-independent for the shared one)
add_library(crane_hinf_objects OBJECT ${CRANE_SOURCES})
set_target_properties(crane_hinf_objects PROPERTIES
                      POSITION_INDEPENDENT_CODE ${CRANE_HINF_BUILD_SHARED}
                      C_VISIBILITY_PRESET hidden)
target_include_directories(crane_hinf_objects PRIVATE csrc generated/c)
if(CMAKE_C_COMPILER_ID MATCHES "GNU|Clang")
  target_compile_options(crane_hinf_objects PRIVATE ${CRANE_FLAGS_WARN} ${CRANE_FLAGS_LIB})
  if(CRANE_HINF_FLOAT32)
    target_compile_options(crane_hinf_objects PRIVATE ${CRANE_FLAGS_FLOAT32})
  endif()
  if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
    target_compile_options(crane_hinf_objects PRIVATE ${CRANE_FLAGS_OPT})
  endif()
endif()

# libm: a library of its own for GCC and Clang everywhere (also newlib in a bare-metal
# cross build, which find_library does not search); part of the C runtime with MSVC
if(MSVC)
  set(CRANE_LIBM "")
else()
  set(CRANE_LIBM m)
endif()

# The static library holds one relocatable object whose hidden symbols are made
# local (as csrc/Makefile does), so it exports the same CRANE_API list as the
# shared one; without objcopy it is a plain archive of the objects.
if(CMAKE_OBJCOPY AND CMAKE_C_COMPILER_ID MATCHES "GNU|Clang")
  set(_all ${CMAKE_CURRENT_BINARY_DIR}/cranehinf_all${CMAKE_C_OUTPUT_EXTENSION})
  add_custom_command(OUTPUT ${_all}
                     COMMAND ${CMAKE_C_COMPILER} -r -nostdlib -o ${_all}
                             $<TARGET_OBJECTS:crane_hinf_objects>
                     COMMAND ${CMAKE_OBJCOPY} --localize-hidden ${_all}
                     DEPENDS crane_hinf_objects $<TARGET_OBJECTS:crane_hinf_objects>
                     COMMAND_EXPAND_LISTS VERBATIM)
  set_source_files_properties(${_all} PROPERTIES EXTERNAL_OBJECT TRUE GENERATED TRUE)
  add_library(crane_hinf_static STATIC ${_all})
  set_target_properties(crane_hinf_static PROPERTIES LINKER_LANGUAGE C)
else()
  add_library(crane_hinf_static STATIC $<TARGET_OBJECTS:crane_hinf_objects>)
endif()
set_target_properties(crane_hinf_static PROPERTIES OUTPUT_NAME ${CRANE_LIB_NAME})
if(CRANE_HINF_BUILD_SHARED)
  add_library(crane_hinf SHARED $<TARGET_OBJECTS:crane_hinf_objects>)
  set_target_properties(crane_hinf PROPERTIES OUTPUT_NAME ${CRANE_LIB_NAME} VERSION ${PROJECT_VERSION}
                        SOVERSION ${CRANE_ABI_VERSION})
  set(_crane_libs crane_hinf crane_hinf_static)
else()
  # crane_hinf::crane_hinf is then the static library, for the same target_link_libraries
  add_library(crane_hinf INTERFACE)
  target_link_libraries(crane_hinf INTERFACE crane_hinf_static)
  set(_crane_libs crane_hinf_static)
endif()
foreach(_t IN LISTS _crane_libs)
  target_include_directories(${_t} PUBLIC
                             $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/csrc>
                             $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
  if(CRANE_LIBM)
    target_link_libraries(${_t} PRIVATE ${CRANE_LIBM})
  endif()
  set_target_properties(${_t} PROPERTIES C_STANDARD 99 C_STANDARD_REQUIRED ON C_EXTENSIONS OFF)
  if(CRANE_HINF_FLOAT32)  # its users must see crane_real = float too
    target_compile_definitions(${_t} PUBLIC CRANE_FLOAT32)
  endif()
endforeach()
add_library(crane_hinf::crane_hinf ALIAS crane_hinf)
add_library(crane_hinf::crane_hinf_static ALIAS crane_hinf_static)

# the examples run on the host: off by default in a cross build
if(CMAKE_CROSSCOMPILING)
  set(_crane_examples OFF)
else()
  set(_crane_examples ON)
endif()
option(CRANE_HINF_BUILD_EXAMPLES "build examples/closed_loop and examples/one_step"
       ${_crane_examples})
if(CRANE_HINF_BUILD_EXAMPLES)
  # closed_loop also drives the internal generated plant model: it links the objects
  add_executable(closed_loop examples/closed_loop.c $<TARGET_OBJECTS:crane_hinf_objects>)
  target_include_directories(closed_loop PRIVATE csrc generated/c)
  if(CRANE_HINF_FLOAT32)  # the whole loop in float: the library's crane_real and model
    target_compile_options(closed_loop PRIVATE -DCRANE_FLOAT32 ${CRANE_FLAGS_FLOAT32_MODEL})
  endif()
  if(CRANE_LIBM)
    target_link_libraries(closed_loop PRIVATE ${CRANE_LIBM})
  endif()
  add_executable(one_step examples/one_step.c)
  target_link_libraries(one_step PRIVATE crane_hinf)
endif()

install(TARGETS crane_hinf crane_hinf_static EXPORT crane_hinfTargets
        LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR}
        ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR}
        RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR}
        INCLUDES DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
install(FILES ${CRANE_PUBLIC_HEADERS} DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
set(_cmake_dir ${CMAKE_INSTALL_LIBDIR}/cmake/crane_hinf)
install(EXPORT crane_hinfTargets NAMESPACE crane_hinf:: DESTINATION ${_cmake_dir})
configure_package_config_file(cmake/crane_hinfConfig.cmake.in
                              ${CMAKE_CURRENT_BINARY_DIR}/crane_hinfConfig.cmake
                              INSTALL_DESTINATION ${_cmake_dir})
# 0.x: a new minor version may change the API
write_basic_package_version_file(${CMAKE_CURRENT_BINARY_DIR}/crane_hinfConfigVersion.cmake
                                 COMPATIBILITY SameMinorVersion)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/crane_hinfConfig.cmake
              ${CMAKE_CURRENT_BINARY_DIR}/crane_hinfConfigVersion.cmake
        DESTINATION ${_cmake_dir})

# pkg-config file, relocatable: paths relative to where it is installed
file(RELATIVE_PATH _pc_to_prefix "/${CMAKE_INSTALL_LIBDIR}/pkgconfig" "/")
set(PC_PREFIX "\${pcfiledir}/${_pc_to_prefix}")
string(REGEX REPLACE "/$" "" PC_PREFIX "${PC_PREFIX}")
set(PC_LIBDIR "\${prefix}/${CMAKE_INSTALL_LIBDIR}")
set(PC_INCLUDEDIR "\${prefix}/${CMAKE_INSTALL_INCLUDEDIR}")
set(PC_VERSION ${PROJECT_VERSION})
set(PC_LIBNAME ${CRANE_LIB_NAME})
if(CRANE_HINF_FLOAT32)
  set(PC_CFLAGS " -DCRANE_FLOAT32")
else()
  set(PC_CFLAGS "")
endif()
configure_file(cmake/crane-hinf.pc.in ${CMAKE_CURRENT_BINARY_DIR}/crane-hinf.pc @ONLY)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/crane-hinf.pc
        DESTINATION ${CMAKE_INSTALL_LIBDIR}/pkgconfig)
