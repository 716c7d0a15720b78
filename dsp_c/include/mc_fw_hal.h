/*
 * mc_fw_hal.h -- the seam between the bench firmware (mc_fw.c) and a board.  Implemented
 * once per target: dsp_c/src/mc_fw_hal_emu.c for the emulated board (buffers that Python
 * drains, simulated time); a bench board implements the same three functions on its
 * UART/RS485 transceiver, CAN controller and timer.
 *
 * Flash (parameter-set commit, bootloader) is the next slice and will add
 * mc_fw_hal_flash_erase/_write/_read here.
 */
#ifndef MC_FW_HAL_H
#define MC_FW_HAL_H

#include <stdint.h>

#include "mc_proto.h"

#ifdef __cplusplus
extern "C" {
#endif

/** Queue n bytes for the RS485 transmitter (the HAL drives DE/RE around them). */
void mc_fw_hal_uart_tx(void *hal, const mc_proto_byte_t *d, uint32_t n);
/** Queue one classical CAN frame (11-bit id, dlc <= 8). */
void mc_fw_hal_can_tx(void *hal, uint32_t id, const mc_proto_byte_t *d, uint32_t dlc);
/** Microseconds since power-on (64-bit: never wraps in practice). */
uint64_t mc_fw_hal_time_us(void *hal);

#ifdef __cplusplus
}
#endif

#endif /* MC_FW_HAL_H */
