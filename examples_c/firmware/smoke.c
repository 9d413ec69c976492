/* Toolchain smoke test: float code after the FPU is enabled, the formatter,
 * the stack high-water mark, and the exit status through semihosting. */
#include "out.h"
#include "platform.h"

static volatile float seed = 1.25f;

int main(void)
{
    float x = seed;
    for (int i = 0; i < 10; i++) {
        x = x * 1.5f - 0.25f;
    }
    out_str("smoke: x = ");
    out_f32(x, 6);
    out_nl();
    out_str("stack high-water mark: ");
    out_u32((uint32_t)platform_stack_high_water());
    out_str(" of ");
    out_u32((uint32_t)platform_stack_reserved());
    out_str(" bytes\n");
    return 7;
}
