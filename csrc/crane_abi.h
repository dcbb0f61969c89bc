/*
 * crane_abi.h: the layout of the library's public structs, for bindings.
 *
 * A binding that mirrors a struct (crane_ctrl/cbackend.py's ctypes classes) checks
 * its copy against the compiler's: crane_abi_sizeof("crane_hinf_tuning") is
 * sizeof(crane_hinf_tuning), crane_abi_offsetof("crane_hinf_tuning", "rho") is
 * offsetof(crane_hinf_tuning, rho). Unknown names give 0 / -1. The status names
 * are crane_status_name, crane_hkf_status_name and crane_sim_status_name.
 */
#ifndef CRANE_ABI_H
#define CRANE_ABI_H

#include <stddef.h>

#include "crane_version.h" /* CRANE_API */

#ifdef __cplusplus
extern "C" {
#endif

/* sizeof the named struct (crane_hinf_tuning, crane_hinf_info, crane_hinf_block,
 * crane_hkf_settings, crane_dhkf_settings, crane_sim_config, crane_cable_limits; the
 * CRANE_FLOAT32 build has no crane_sim_config and crane_cable_limits), 0 if the name
 * is unknown. */
CRANE_API size_t crane_abi_sizeof(const char *type);

/* offsetof(type, field) in bytes, -1 if the type or the field is unknown. */
CRANE_API long crane_abi_offsetof(const char *type, const char *field);

/* The i-th field name of the named struct (declaration order), NULL past the end. */
CRANE_API const char *crane_abi_field(const char *type, int i);

#ifdef __cplusplus
}
#endif

#endif /* CRANE_ABI_H */
