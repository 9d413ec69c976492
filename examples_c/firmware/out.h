/* A tiny formatter over platform_write(), identical on the firmware and the
 * host, so that both print the same text for the same numbers (no printf:
 * newlib's pulls in malloc and double-precision soft-float). */
#ifndef BF_FIRMWARE_OUT_H
#define BF_FIRMWARE_OUT_H

#include <stdint.h>

void out_str(const char *s);
void out_u32(uint32_t v);
void out_i32(int32_t v);
/* Fixed point with `decimals` (0..9) digits after the point, rounded half
 * away from zero; "nan", "inf", "-inf" for non-finite values. */
void out_f32(float v, int decimals);
void out_nl(void);

#endif
