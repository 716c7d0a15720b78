/*
 * mc_fw_hal.h -- the seam between the bench firmware (mc_fw.c) and a board.  Implemented
 * once per target: dsp_c/host/mc_fw_hal_emu.c for the emulated board (buffers that Python
 * drains, simulated time); a bench board implements the same four functions on its
 * UART/RS485 transceiver, CAN controller, timer and reset (watchdog or system reset).
 *
 * Flash: the bootloader (mc_boot.c) reaches the flash through an mc_boot_flash_t seam
 * (read / sector erase / program, mc_boot.h) that the board's HAL fills in and hands to
 * mc_boot_init(); the emulated board's is a byte array (mc_fw_hal_emu.c).  A function-pointer
 * seam rather than link-time functions, so builds without flash (the protocol fuzz runner)
 * link the same firmware sources.
 */
#ifndef MC_FW_HAL_H
#define MC_FW_HAL_H

#include <stdint.h>

#include "mc_proto.h"

#ifdef __cplusplus
extern "C" {
#endif

/** Queue n bytes (one frame) for the RS485 transmitter (the HAL drives DE/RE around them): 1 when
 * queued whole (or discarded by a board without a link), 0 when the queue lacks room for all n
 * and nothing was queued (never part of a frame: the receiver would lose the next frame's start
 * too; XCP DAQ on SxI counts it as an overload). */
uint32_t mc_fw_hal_uart_tx(void *hal, const mc_proto_byte_t *d, uint32_t n);
/** Queue one classical CAN frame (11-bit id, dlc <= 8): 1 when queued (or discarded by a board
 * without CAN), 0 when the transmit queue is full and the frame is lost (XCP DAQ counts it as an
 * overload rather than waiting). */
uint32_t mc_fw_hal_can_tx(void *hal, uint32_t id, const mc_proto_byte_t *d, uint32_t dlc);
/** Microseconds since power-on (64-bit: never wraps in practice). */
uint64_t mc_fw_hal_time_us(void *hal);
/** Restart the board (the reset command): called right after the answer was queued, so a
 * board waits for its transmitters to drain, then resets as at power-on (on a bench board it
 * does not return; the emulated board restarts once the host has taken the answer). */
void mc_fw_hal_reset(void *hal);

#ifdef __cplusplus
}
#endif

#endif /* MC_FW_HAL_H */
