/*
 * crane_version: the version of the crane-hinf C library and the export macro
 * of its public API.
 *
 * CRANE_HINF_VERSION_MAJOR/MINOR/PATCH equal crane_ctrl.__version__ (a test
 * checks it); CMakeLists.txt reads them from this file. crane_hinf_version()
 * returns the version the library was built as, so a program can compare it
 * with the header it was compiled against.
 *
 * CRANE_HINF_ABI_VERSION is the shared library's SONAME number
 * (libcranehinf.so.<ABI>): it changes whenever a public struct layout or a
 * signature changes incompatibly; the exported symbols are listed in
 * csrc/abi/libcranehinf.symbols (compared by the suite).
 *
 * CRANE_API marks the documented entry points. The library is built with
 * -fvisibility=hidden, so only functions declared with CRANE_API are exported
 * from libcranehinf.so; the generated model (crane_model.c) and all helpers
 * stay internal to it (other compilers: CRANE_API is empty, everything is
 * visible as in any C library without visibility control).
 */
#ifndef CRANE_VERSION_H
#define CRANE_VERSION_H

#define CRANE_HINF_VERSION_MAJOR 0
#define CRANE_HINF_VERSION_MINOR 1
#define CRANE_HINF_VERSION_PATCH 0
#define CRANE_HINF_VERSION_STRING "0.1.0"
#define CRANE_HINF_ABI_VERSION 1

#ifndef CRANE_API /* a program embedding the sources may predefine it (e.g. empty) */
#if defined(__GNUC__) && __GNUC__ >= 4 /* GCC and Clang */
#define CRANE_API __attribute__((visibility("default")))
#else
#define CRANE_API
#endif
#endif

#ifdef __cplusplus
extern "C" {
#endif

/* The library's version as "MAJOR.MINOR.PATCH" (CRANE_HINF_VERSION_STRING of
 * the build). Static storage; never NULL; thread-safe. */
CRANE_API const char *crane_hinf_version(void);

#ifdef __cplusplus
}
#endif

#endif /* CRANE_VERSION_H */
