#include "fwmath.h"

#include <stdint.h>

static float from_bits(uint32_t u)
{
    union {
        uint32_t u;
        float f;
    } v;
    v.u = u;
    return v.f;
}

static uint32_t to_bits(float f)
{
    union {
        uint32_t u;
        float f;
    } v;
    v.f = f;
    return v.u;
}

float fw_expf(float x)
{
    if (x != x) {
        return x;
    }
    if (x > 88.7f) {
        return from_bits(0x7f800000u);
    }
    if (x < -87.3f) {
        return 0.0f;
    }
    /* x = k ln 2 + r with |r| <= ln 2 / 2; ln 2 split in a high part exact
     * in float and a low part (Cody-Waite). */
    const float ln2_hi = 0.693145751953125f;
    const float ln2_lo = 1.428606765330187e-06f;
    float kf = x * 1.4426950408889634f;
    int k = (int)(kf < 0.0f ? kf - 0.5f : kf + 0.5f);
    float r = (x - (float)k * ln2_hi) - (float)k * ln2_lo;
    /* Taylor to degree 7: |r|^8 / 8! < 6e-9 on the interval. */
    float p = 1.0f / 5040.0f;
    p = p * r + 1.0f / 720.0f;
    p = p * r + 1.0f / 120.0f;
    p = p * r + 1.0f / 24.0f;
    p = p * r + 1.0f / 6.0f;
    p = p * r + 0.5f;
    p = p * r + 1.0f;
    p = p * r + 1.0f;
    /* Scale by 2^k in two steps so that k = -126 .. 128 stay representable. */
    int k1 = k / 2;
    int k2 = k - k1;
    return p * from_bits((uint32_t)(127 + k1) << 23) * from_bits((uint32_t)(127 + k2) << 23);
}

float fw_logf(float x)
{
    if (x != x || x < 0.0f) {
        return from_bits(0x7fc00000u);
    }
    if (x == 0.0f) {
        return -from_bits(0x7f800000u);
    }
    if (to_bits(x) >= 0x7f800000u) {
        return x;
    }
    int e = 0;
    if (x < 1.1754944e-38f) {
        x *= 16777216.0f; /* subnormal: scale by 2^24 first */
        e = -24;
    }
    uint32_t u = to_bits(x);
    e += (int)((u >> 23) & 0xffu) - 127;
    float m = from_bits((u & 0x007fffffu) | 0x3f800000u); /* [1, 2) */
    if (m > 1.41421356f) {
        m *= 0.5f;
        e += 1;
    }
    /* ln m = 2 atanh(s), s = (m - 1) / (m + 1), |s| <= 0.1716. */
    float s = (m - 1.0f) / (m + 1.0f);
    float s2 = s * s;
    float p = 1.0f / 11.0f;
    p = p * s2 + 1.0f / 9.0f;
    p = p * s2 + 1.0f / 7.0f;
    p = p * s2 + 1.0f / 5.0f;
    p = p * s2 + 1.0f / 3.0f;
    p = p * s2 + 1.0f;
    return 2.0f * s * p + (float)e * 0.6931471805599453f;
}

float fw_softplusf(float x)
{
    if (x > 20.0f) {
        return x + fw_expf(-x);
    }
    if (x < -16.0f) {
        return fw_expf(x); /* 1 + e^x rounds to 1 here */
    }
    return fw_logf(1.0f + fw_expf(x));
}
