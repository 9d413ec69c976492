#include "out.h"

#include "platform.h"

void out_str(const char *s)
{
    platform_write(s);
}

void out_nl(void)
{
    platform_write("\n");
}

static char *u32_digits(uint32_t v, char *end)
{
    *end = '\0';
    do {
        *--end = (char)('0' + v % 10u);
        v /= 10u;
    } while (v != 0u);
    return end;
}

void out_u32(uint32_t v)
{
    char buf[12];
    platform_write(u32_digits(v, buf + sizeof buf - 1));
}

void out_i32(int32_t v)
{
    if (v < 0) {
        platform_write("-");
        out_u32((uint32_t)0 - (uint32_t)v);
    } else {
        out_u32((uint32_t)v);
    }
}

void out_f32(float v, int decimals)
{
    if (v != v) {
        platform_write("nan");
        return;
    }
    if (decimals < 0) {
        decimals = 0;
    }
    if (decimals > 9) {
        decimals = 9;
    }
    uint64_t scale = 1u;
    for (int i = 0; i < decimals; i++) {
        scale *= 10u;
    }
    float a = v < 0.0f ? -v : v;
    /* Beyond 2^63 / scale the integer part does not fit: print "inf". */
    if (a > 9.2e18f / (float)scale) {
        platform_write(v < 0.0f ? "-inf" : "inf");
        return;
    }
    /* Split in float first so that the rounding is that of one float
     * multiply, the same on both machines. */
    float ip = (float)(uint64_t)a;
    uint64_t whole = (uint64_t)ip;
    uint64_t frac = (uint64_t)((a - ip) * (float)scale + 0.5f);
    if (frac >= scale) {
        whole += 1u;
        frac -= scale;
    }
    if (v < 0.0f && (whole != 0u || frac != 0u)) {
        platform_write("-");
    }
    char buf[24];
    char *end = buf + sizeof buf - 1;
    *end = '\0';
    char *p = end;
    for (int i = 0; i < decimals; i++) {
        *--p = (char)('0' + frac % 10u);
        frac /= 10u;
    }
    if (decimals > 0) {
        *--p = '.';
    }
    do {
        *--p = (char)('0' + whole % 10u);
        whole /= 10u;
    } while (whole != 0u);
    platform_write(p);
}
