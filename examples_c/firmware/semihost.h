/* ARM semihosting (the host debugger, here QEMU with -semihosting, services
 * calls made with `bkpt 0xAB` on M-profile cores). Only what the firmware
 * needs: write a string to the host console and exit with a status. */
#ifndef BF_FIRMWARE_SEMIHOST_H
#define BF_FIRMWARE_SEMIHOST_H

#include <stdint.h>

/* SYS_WRITE0: write a NUL-terminated string to the debug console. */
void semihost_write0(const char *s);

/* SYS_EXIT_EXTENDED with ADP_Stopped_ApplicationExit: QEMU exits with
 * `status` as its own exit status. Never returns. */
__attribute__((noreturn)) void semihost_exit(uint32_t status);

#endif
