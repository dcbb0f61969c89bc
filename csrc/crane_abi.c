/* crane_abi.c: struct sizes and field offsets of the public structs (crane_abi.h). */
#include "crane_abi.h"

#include <string.h>

#include "crane_cables.h"
#include "crane_dhkf.h"
#include "crane_hinf.h"
#include "crane_hkf.h"
#ifndef CRANE_FLOAT32 /* the float32 build has no closed loop (crane_real.h) */
#include "crane_sim.h"
#endif

typedef struct {
    const char *type;
    const char *field;
    size_t offset;
} crane_abi_entry;

#define F(T, f) { #T, #f, offsetof(T, f) }

static const crane_abi_entry FIELDS[] = {
    F(crane_hinf_tuning, Q), F(crane_hinf_tuning, L), F(crane_hinf_tuning, r),
    F(crane_hinf_tuning, rho), F(crane_hinf_tuning, tol), F(crane_hinf_tuning, nL),
    F(crane_hinf_tuning, max_iter),
    F(crane_hinf_info, A), F(crane_hinf_info, B), F(crane_hinf_info, residual),
    F(crane_hinf_info, step), F(crane_hinf_info, iterations), F(crane_hinf_info, failed_check),
    F(crane_hinf_info, backward_error), F(crane_hinf_info, margin),
    F(crane_hinf_block, xhat), F(crane_hinf_block, u_prev), F(crane_hinf_block, x_d),
    F(crane_hinf_block, u_ff), F(crane_hinf_block, p), F(crane_hinf_block, tuning),
    F(crane_hinf_block, P_warm), F(crane_hinf_block, u), F(crane_hinf_block, K),
    F(crane_hinf_block, P), F(crane_hinf_block, info), F(crane_hinf_block, work),
    F(crane_hkf_settings, p), F(crane_hkf_settings, W), F(crane_hkf_settings, Q),
    F(crane_hkf_settings, R), F(crane_hkf_settings, theta_bar), F(crane_hkf_settings, Ts),
    F(crane_hkf_settings, substeps), F(crane_hkf_settings, hold),
    F(crane_dhkf_settings, base), F(crane_dhkf_settings, q), F(crane_dhkf_settings, q_x_rest),
    F(crane_dhkf_settings, motion_speed), F(crane_dhkf_settings, motion_rate),
#ifndef CRANE_FLOAT32
    F(crane_sim_config, p_model), F(crane_sim_config, p_plant), F(crane_sim_config, Ts),
    F(crane_sim_config, substeps), F(crane_sim_config, n), F(crane_sim_config, use_filter),
    F(crane_sim_config, hold), F(crane_sim_config, mass_estimate),
    F(crane_sim_config, mass_range), F(crane_sim_config, tension_projection),
    F(crane_sim_config, cables),
    F(crane_sim_config, n_rho_fallback), F(crane_sim_config, rho_fallback),
    F(crane_sim_config, rho_backoff),
#endif
    F(crane_cable_limits, motors), F(crane_cable_limits, tension_band),
    F(crane_cable_limits, torque_limit), F(crane_cable_limits, drum),
};

#undef F

typedef struct {
    const char *type;
    size_t size;
} crane_abi_size;

static const crane_abi_size SIZES[] = {
    { "crane_hinf_tuning", sizeof(crane_hinf_tuning) },
    { "crane_hinf_info", sizeof(crane_hinf_info) },
    { "crane_hinf_block", sizeof(crane_hinf_block) },
    { "crane_hkf_settings", sizeof(crane_hkf_settings) },
    { "crane_dhkf_settings", sizeof(crane_dhkf_settings) },
#ifndef CRANE_FLOAT32
    { "crane_sim_config", sizeof(crane_sim_config) },
#endif
    { "crane_cable_limits", sizeof(crane_cable_limits) },
};

size_t crane_abi_sizeof(const char *type)
{
    size_t i;
    if (type == NULL) return 0;
    for (i = 0; i < sizeof SIZES / sizeof SIZES[0]; ++i)
        if (strcmp(SIZES[i].type, type) == 0) return SIZES[i].size;
    return 0;
}

long crane_abi_offsetof(const char *type, const char *field)
{
    size_t i;
    if (type == NULL || field == NULL) return -1;
    for (i = 0; i < sizeof FIELDS / sizeof FIELDS[0]; ++i)
        if (strcmp(FIELDS[i].type, type) == 0 && strcmp(FIELDS[i].field, field) == 0)
            return (long)FIELDS[i].offset;
    return -1;
}

const char *crane_abi_field(const char *type, int i)
{
    size_t k;
    int seen = 0;
    if (type == NULL || i < 0) return NULL;
    for (k = 0; k < sizeof FIELDS / sizeof FIELDS[0]; ++k)
        if (strcmp(FIELDS[k].type, type) == 0 && seen++ == i) return FIELDS[k].field;
    return NULL;
}
