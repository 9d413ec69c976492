/* What the study needs from the machine it runs on: a console and the stack
 * figures. startup.c implements it for the firmware (semihosting, painted
 * stack), host.c for a hosted build of the same study. */
#ifndef BF_FIRMWARE_PLATFORM_H
#define BF_FIRMWARE_PLATFORM_H

#include <stddef.h>

/* Write a NUL-terminated string to the console. */
void platform_write(const char *s);

/* Bytes reserved for the stack (0 on the host). */
size_t platform_stack_reserved(void);

/* Deepest stack use since start, in bytes (0 on the host: not measured). */
size_t platform_stack_high_water(void);

#endif
