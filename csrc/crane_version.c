/* crane_version.c: crane_hinf_version() (see crane_version.h). */
#include "crane_version.h"

const char *crane_hinf_version(void)
{
    return CRANE_HINF_VERSION_STRING;
}
