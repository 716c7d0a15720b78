/*
 * mc_fw_hal_mute.c -- the link half of the HAL seam for an image with no link: transmitted
 * bytes and frames are dropped.  The programs that step the firmware without a host (the
 * instruction counter of the qemu-m3 board, the host's board image for the A2L) link it and
 * give their own mc_fw_hal_time_us.
 */
#include <stdint.h>

#include "mc_fw_hal.h"

uint32_t mc_fw_hal_uart_tx(void *hal, const mc_proto_byte_t *d, uint32_t n)
{
    (void)hal;
    (void)d;
    (void)n;
    return 1u; /* discarded, not lost to a full queue */
}

uint32_t mc_fw_hal_can_tx(void *hal, uint32_t id, const mc_proto_byte_t *d, uint32_t dlc)
{
    (void)hal;
    (void)id;
    (void)d;
    (void)dlc;
    return 1u; /* discarded, not lost to a full queue */
}
