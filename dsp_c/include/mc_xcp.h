/*
 * mc_xcp.h -- the board's XCP slave (ASAM MCD-1 XCP 1.x), command processor: one CTO in, one
 * response out, over a memory window.  First slice: CONNECT, DISCONNECT, GET_STATUS, SYNCH,
 * SET_MTA, UPLOAD, SHORT_UPLOAD (read-only measurement); DOWNLOAD (calibration through the
 * parameter write's checks) and DAQ are next.
 *
 * Addresses: an XCP address A (address extension 0) is byte A - base of the window mem[0 ..
 * size): the firmware opens its own mc_fw_t (mc_fw.c) with base = the link address of the
 * instance, so the A2L's addresses (hilkit a2l: the DWARF of the board image) reach the same
 * members on the target and on the emulated board.  Nothing outside the window is readable.
 * Byte addressing (ADDRESS_GRANULARITY_BYTE), Intel byte order, MAX_CTO = MAX_DTO = 8 (XCP on
 * classical CAN), no block mode.  On a C28x (16-bit addressable unit) the slave belongs on the
 * Cortex-M3 master core with the window in shared RAM.
 *
 * Portability as mc_proto.h: C99, no malloc, no globals; every input accepted (lengths checked
 * before every access; tests/test_calibration.py fuzzes it under UBSan + ASan with
 * dsp_c/host/mc_xcp_fuzz.c).
 */
#ifndef MC_XCP_H
#define MC_XCP_H

#include <stdint.h>

#include "mc_proto.h"

#ifdef __cplusplus
extern "C" {
#endif

/* The standard's codes (XCP part 2: protocol layer). */
#define MC_XCP_MAX_CTO 8u
#define MC_XCP_MAX_DTO 8u
#define MC_XCP_CMD_CONNECT 0xFFu
#define MC_XCP_CMD_DISCONNECT 0xFEu
#define MC_XCP_CMD_GET_STATUS 0xFDu
#define MC_XCP_CMD_SYNCH 0xFCu
#define MC_XCP_CMD_SET_MTA 0xF6u
#define MC_XCP_CMD_UPLOAD 0xF5u
#define MC_XCP_CMD_SHORT_UPLOAD 0xF4u
#define MC_XCP_PID_RES 0xFFu
#define MC_XCP_PID_ERR 0xFEu
#define MC_XCP_ERR_CMD_SYNCH 0x00u
#define MC_XCP_ERR_CMD_UNKNOWN 0x20u
#define MC_XCP_ERR_CMD_SYNTAX 0x21u
#define MC_XCP_ERR_OUT_OF_RANGE 0x22u
#define MC_XCP_ERR_ACCESS_DENIED 0x24u

typedef struct {
    uint32_t connected;
    uint32_t mta;  /**< memory transfer address (XCP address) of the next UPLOAD */
    uint32_t base; /**< XCP address of mem[0] */
    uint32_t size; /**< bytes in the window */
    const void *mem;
} mc_xcp_t;

/** Disconnected, the window mem[0 .. size) at XCP address base. */
void mc_xcp_init(mc_xcp_t *x, const void *mem, uint32_t size, uint32_t base);
/** One command packet cto[0 .. n) (n <= 8 on CAN): writes the response to res (room for
 * MC_XCP_MAX_CTO bytes) and returns its length, 0 for no response (any command but CONNECT
 * while disconnected, or an empty packet). */
uint32_t mc_xcp_command(mc_xcp_t *x, const mc_proto_byte_t *cto, uint32_t n, mc_proto_byte_t *res);

#ifdef __cplusplus
}
#endif

#endif /* MC_XCP_H */
