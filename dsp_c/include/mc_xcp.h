/*
 * mc_xcp.h -- the board's XCP slave (ASAM MCD-1 XCP 1.x), command processor: one CTO in, one
 * response out, over a memory window.  CONNECT, DISCONNECT, GET_STATUS, SYNCH,
 * GET_COMM_MODE_INFO, GET_ID, SET_MTA, UPLOAD, SHORT_UPLOAD (measurement), DOWNLOAD (calibration,
 * standard mode); DAQ is next.
 *
 * Addresses: an XCP address A (address extension 0) is byte A - base of the window mem[0 ..
 * size): the firmware opens its own mc_fw_t (mc_fw.c) with base = the link address of the
 * instance, so the A2L's addresses (hilkit a2l: the DWARF of the board image) reach the same
 * members on the target and on the emulated board.  Nothing outside the window is readable but
 * the identification (below).
 *
 * Identification (GET_ID, the EPK): a second, read-only region, the build's identification
 * string (mc_xcp_identification: the firmware's mc_fw_epk) at its own XCP address id_addr (its
 * link address, the A2L's ADDR_EPK).  GET_ID of type 0 (ASCII text) or 5 (EPK, XCP 1.3) answers
 * transfer mode 0 and the string's length and sets the MTA to id_addr: the master UPLOADs it.
 * SHORT_UPLOAD at id_addr reads the same bytes (how a tool compares the A2L's EPK with the
 * slave's).  Other types (the A2L's file name, a URL, ...) are not held: ERR_OUT_OF_RANGE; so is
 * every type before an identification is set.  The region is never writable
 * (ERR_WRITE_PROTECTED); a read that is neither wholly in the window nor wholly in the region
 * is ERR_ACCESS_DENIED.
 *
 * Writes (DOWNLOAD): the slave never stores into the window itself.  Only the calibration range
 * [wr_off, wr_off + wr_size) of the window is writable (mc_xcp_calibration; none after
 * mc_xcp_init), in whole MC_XCP_WORD-byte words aligned to the range's start; elsewhere a
 * DOWNLOAD is refused: ERR_ACCESS_DENIED outside the window, ERR_WRITE_PROTECTED inside it.  A
 * word is 8 bytes and a CAN DOWNLOAD carries at most 6, so the bytes of successive DOWNLOADs
 * are staged: the first must start on a word of the range (else ERR_OUT_OF_RANGE), each next
 * one continue at the MTA where the last ended; when a DOWNLOAD ends on a word boundary, the
 * staged words go to the write callback in one call, which checks and applies them all or
 * nothing (its refusal is this DOWNLOAD's error).  Until then nothing in the window changed.
 * Any other command (and a DOWNLOAD that does not continue the stage) drops a pending stage:
 * an unfinished word is never written.  A refused DOWNLOAD changes nothing: neither the window,
 * nor the MTA, nor the stage (a repeated DOWNLOAD gets the same answer).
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
#define MC_XCP_CMD_GET_COMM_MODE_INFO 0xFBu
#define MC_XCP_CMD_GET_ID 0xFAu
#define MC_XCP_CMD_SET_MTA 0xF6u
#define MC_XCP_CMD_UPLOAD 0xF5u
#define MC_XCP_CMD_SHORT_UPLOAD 0xF4u
#define MC_XCP_CMD_DOWNLOAD 0xF0u
#define MC_XCP_PID_RES 0xFFu
#define MC_XCP_PID_ERR 0xFEu
#define MC_XCP_ERR_CMD_SYNCH 0x00u
#define MC_XCP_ERR_CMD_UNKNOWN 0x20u
#define MC_XCP_ERR_CMD_SYNTAX 0x21u
#define MC_XCP_ERR_OUT_OF_RANGE 0x22u
#define MC_XCP_ERR_WRITE_PROTECTED 0x23u
#define MC_XCP_ERR_ACCESS_DENIED 0x24u
#define MC_XCP_ERR_MEMORY_OVERFLOW 0x30u
#define MC_XCP_ERR_RESOURCE_TEMPORARY_NOT_ACCESSIBLE 0x33u
/** GET_ID's requested identification types that the slave answers: ASCII text, the EPK */
#define MC_XCP_ID_ASCII 0u
#define MC_XCP_ID_EPK 5u
/** CONNECT's RESOURCE byte: calibration and paging (CAL/PAG, bit 0) */
#define MC_XCP_RESOURCE_CAL_PAG 0x01u

/** The write granularity of the calibration range: whole int64 codes. */
#define MC_XCP_WORD 8u
/** Bytes one staged write may hold (a larger one: ERR_MEMORY_OVERFLOW, nothing written). */
#ifndef MC_XCP_STAGE_MAX
#define MC_XCP_STAGE_MAX 256u
#endif

/** The write callback: words bytes[0 .. n) for window offsets [off, off + n) (off and n whole
 * words inside the calibration range).  Checks and applies all or nothing; returns 0, or the
 * MC_XCP_ERR_* code of the refusal (then nothing changed). */
typedef uint32_t (*mc_xcp_write_fn)(void *ctx, uint32_t off, const unsigned char *bytes, uint32_t n);

typedef struct {
    uint32_t connected;
    uint32_t mta;  /**< memory transfer address (XCP address) of the next UPLOAD */
    uint32_t base; /**< XCP address of mem[0] */
    uint32_t size; /**< bytes in the window */
    const void *mem;
    /* calibration (DOWNLOAD): the writable range and its callback; wr_size 0: read-only */
    uint32_t wr_off, wr_size;
    mc_xcp_write_fn write;
    void *ctx;
    uint32_t stage_addr; /**< XCP address of the staged write's first byte */
    uint32_t stage_n;    /**< bytes staged, 0: none */
    unsigned char stage[MC_XCP_STAGE_MAX];
    /* identification (GET_ID, the EPK): read-only bytes id[0 .. id_size) at XCP address id_addr */
    const char *id;
    uint32_t id_size, id_addr;
} mc_xcp_t;

/** Disconnected, the window mem[0 .. size) at XCP address base, read-only (no calibration), no
 * identification. */
void mc_xcp_init(mc_xcp_t *x, const void *mem, uint32_t size, uint32_t base);
/** Open window bytes [wr_off, wr_off + wr_size) for DOWNLOAD through write(ctx, ...); the range
 * is clipped to the window and to whole words.  CONNECT then advertises CAL/PAG. */
void mc_xcp_calibration(mc_xcp_t *x, uint32_t wr_off, uint32_t wr_size, mc_xcp_write_fn write, void *ctx);
/** The identification id[0 .. size) (the EPK, without its NUL), readable at XCP address addr
 * and named by GET_ID; it should not overlap the window (where it does, the window is read). */
void mc_xcp_identification(mc_xcp_t *x, const char *id, uint32_t size, uint32_t addr);
/** One command packet cto[0 .. n) (n <= 8 on CAN): writes the response to res (room for
 * MC_XCP_MAX_CTO bytes) and returns its length, 0 for no response (any command but CONNECT
 * while disconnected, or an empty packet). */
uint32_t mc_xcp_command(mc_xcp_t *x, const mc_proto_byte_t *cto, uint32_t n, mc_proto_byte_t *res);

#ifdef __cplusplus
}
#endif

#endif /* MC_XCP_H */
