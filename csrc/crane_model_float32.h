/*
 * crane_model_float32.h: force-included (-include) when the generated model
 * (generated/c/crane_model.c) is compiled for the single-precision build
 * (-DCRANE_FLOAT32 -Dcasadi_real=float): its libm calls become the float
 * versions. <math.h> comes first, so its own declarations keep their names
 * (<tgmath.h> would do this, but newlib's cannot be used).
 */
#ifndef CRANE_MODEL_FLOAT32_H
#define CRANE_MODEL_FLOAT32_H
#include <math.h>
#define sin sinf
#define cos cosf
#define sqrt sqrtf
#define pow powf
#define atan2 atan2f
#define fabs fabsf
#define exp expf
#define log logf
#endif
