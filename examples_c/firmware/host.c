/* platform.h for a hosted build of the firmware study: the console is
 * stdout, and the stack is not measured. main() is the study's own. */
#include <stdio.h>

#include "platform.h"

void platform_write(const char *s)
{
    fputs(s, stdout);
}

size_t platform_stack_reserved(void)
{
    return 0;
}

size_t platform_stack_high_water(void)
{
    return 0;
}
