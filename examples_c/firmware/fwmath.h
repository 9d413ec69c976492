/* Single-precision exp and log for the study's own arithmetic (the beta grid
 * and, until the C API offers query selection, the information gain of a
 * comparison). Plain C, identical on the firmware and the host, so that both
 * builds compute the same numbers from the same inputs; no libm needed. */
#ifndef BF_FIRMWARE_FWMATH_H
#define BF_FIRMWARE_FWMATH_H

/* e^x: relative error below 1e-6; 0 below -87.3, +inf above 88.7. */
float fw_expf(float x);
/* ln x for x > 0 (relative error below 1e-6); -inf at 0, nan below 0. */
float fw_logf(float x);
/* ln(1 + e^x) without overflow. */
float fw_softplusf(float x);

#endif
