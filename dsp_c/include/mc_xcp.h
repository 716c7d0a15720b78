/*
 * mc_xcp.h -- the board's XCP slave (ASAM MCD-1 XCP 1.x), command processor: one CTO in, one
 * response out, over a memory window.  CONNECT, DISCONNECT, GET_STATUS, SYNCH,
 * GET_COMM_MODE_INFO, GET_ID, SET_MTA, UPLOAD, SHORT_UPLOAD (measurement), DOWNLOAD and
 * DOWNLOAD_NEXT (calibration, standard and master block mode), dynamic DAQ (below).
 *
 * Addresses: an XCP address A (address extension 0) is byte A - base of the window mem[0 ..
 * size): the firmware opens its own mc_fw_t (mc_fw.c) with base = the link address of the
 * instance, so the A2L's addresses (hilkit a2l: the DWARF of the board image) reach the same
 * members on the target and on the emulated board.  Nothing outside the window is readable but
 * the identification (below).
 *
 * Identification (GET_ID, the EPK, the names): a second, read-only region at its own XCP address
 * id_addr (mc_xcp_identification: the firmware's mc_fw_epk at its link address, the A2L's
 * ADDR_EPK), NUL-terminated strings back to back: the EPK, the A2L's name, then the name of each
 * event channel (MC_XCP_EVENT_NAMES; hil/a2l.py writes the A2L's EVENTs from the same macro).
 * GET_ID answers transfer mode 0 (mode bit 0 clear: the identification is not in the answer --
 * an 8-byte CTO has no room past its length) and the string's length without its NUL, and sets
 * the MTA to the string: the master UPLOADs it.  Type 0 (ASCII text) and 5 (EPK, XCP 1.3): the
 * EPK, the MTA id_addr (SHORT_UPLOAD at id_addr reads the same bytes: how a tool compares the
 * A2L's EPK with the slave's); type 1 (ASAM-MC2 file name without path and extension): the A2L's
 * name (mc_fw.h: the name hilkit a2l writes as the A2L's MODULE).  Other types (the name with
 * path, a URL, the file itself, user types), and a type whose string is missing or empty, are
 * not held: ERR_OUT_OF_RANGE; so is every type before an identification is set.
 * GET_DAQ_EVENT_INFO answers the event's name length the same way and sets the MTA to it (length
 * 0, the MTA unchanged, when the region holds no name for it).  The region is never writable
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
 *
 * Master block mode (GET_COMM_MODE_INFO: MAX_BS MC_XCP_MAX_BS, MIN_ST 0): a DOWNLOAD whose count
 * exceeds the packet's MAX_CTO - 2 bytes opens a block of that many bytes, a whole write: whole
 * words (at most MC_XCP_BLOCK_MAX), starting on a word of the range, wholly inside it (else its
 * error at once, as for a standard DOWNLOAD; nothing opened).  It and every DOWNLOAD_NEXT but
 * the last are not answered; each DOWNLOAD_NEXT carries the count still to come, which must be
 * the slave's (else ERR_SEQUENCE with the expected count in byte 2, and the block dropped: a
 * lost or duplicated packet never completes a block).  The last packet hands the block to the
 * write callback (all or nothing) and is answered with its result; a refused block is dropped
 * whole.  A standard DOWNLOAD that carries exactly the rest at the block's MTA also ends it
 * (pyxcp 0.29's push sends the rest of a block of one full packet so); any other DOWNLOAD while
 * a block is open is ERR_SEQUENCE and drops it, any other command drops it silently.
 *
 * A DOWNLOAD repeated after a lost answer.  A master whose DOWNLOAD went unanswered does not
 * know whether the slave acted; the standard's recovery is SYNCH, SET_MTA to that DOWNLOAD's
 * address, the same DOWNLOAD again.  Two guards make that safe:
 *  - the write's completing DOWNLOAD (the one that applied it) is remembered with its address:
 *    the same bytes again at that address, with no other DOWNLOAD between, are answered
 *    positively and not applied again.  It is unambiguous on any transport: a completing
 *    DOWNLOAD of at most 6 bytes ends on a word, so it starts inside one, where no new write may
 *    start.  (A repeat of a non-completing DOWNLOAD finds its stage dropped by the SYNCH: the
 *    rest is ERR_OUT_OF_RANGE and nothing is applied; the master restarts the write.)
 *  - on XCP on SxI the frame's CTR tells a copy of a frame from a new one (mc_xcp_command_ctr:
 *    a master counts its frames, pyxcp does): a command frame with the previous one's CTR and
 *    bytes -- a retransmitted or duplicated frame -- gets the previous answer again (or none,
 *    as the first had) and is not executed: a DOWNLOAD not continued at the moved MTA, an
 *    UPLOAD or a WRITE_DAQ not applied to the next address.  CONNECT is always executed (a new
 *    master starts its count anew).
 * On CAN nothing in a frame counts: a copy of a standard DOWNLOAD (CAN's retransmission after
 * an error in the last bit can deliver one twice) is the next DOWNLOAD at the moved MTA.  For
 * one or two codes (6 + 2, 6 + 6 + 4 bytes) a copy can never end a write on a word with its
 * bytes shifted -- it leaves the code old, answered positively: a master that must know reads
 * back -- but from three codes on it can; so larger writes belong in block mode, where the
 * remaining counts catch a copy.  pyxcp 0.29's own error handler repeats a DOWNLOAD after
 * SET_MTA to the start of the whole transfer (its last SET_MTA), not to the lost DOWNLOAD's
 * address: after a lost final answer its repeat is staged as a new write and the code stands
 * as applied once; after a lost final request it stays old though answered positively -- which
 * is why hilkit's host turns that handler off and reports a timeout instead.
 *
 * DAQ (synchronous measurement; mc_xcp_daq_io opens it, CONNECT then advertises DAQ): dynamic
 * configuration only -- FREE_DAQ, ALLOC_DAQ, ALLOC_ODT, ALLOC_ODT_ENTRY in the standard's
 * sequence (else ERR_SEQUENCE), SET_DAQ_PTR, WRITE_DAQ, SET_DAQ_LIST_MODE, GET_DAQ_LIST_MODE,
 * START_STOP_DAQ_LIST, START_STOP_SYNCH, GET_DAQ_CLOCK, GET_DAQ_PROCESSOR_INFO,
 * GET_DAQ_RESOLUTION_INFO, GET_DAQ_EVENT_INFO, DTO_CTR_PROPERTIES -- from fixed pools of
 * MC_XCP_DAQ_LISTS lists, MC_XCP_DAQ_ODTS ODTs and MC_XCP_DAQ_ENTRIES ODT entries shared by all
 * lists (a request past a pool: ERR_MEMORY_OVERFLOW, nothing allocated; GET_DAQ_PROCESSOR_INFO's
 * MAX_DAQ is the lists allocated, MIN_DAQ + DAQ_COUNT as the standard has it for dynamic lists,
 * the A2L's DYNAMIC the pool).  An ODT entry is 1 ..
 * MC_XCP_ODT_ENTRY_MAX bytes (extension 0, no bit entries) wholly inside the window or the
 * identification, the region a SHORT_UPLOAD reads (else ERR_ACCESS_DENIED); an ODT holds at
 * most MAX_DTO bytes with its PID and, in the first ODT of a list, the counter and timestamp its
 * mode asks for (else ERR_DAQ_CONFIG).  A refused configuration command changes nothing.  The
 * firmware calls mc_xcp_daq_event(event) once per period of the event: every ODT of every
 * running list on that event is sampled then and sent as one DTO through the dto callback:
 * identification field "absolute ODT number" (PID = the list's FIRST_PID + relative ODT, 1 byte,
 * so an ODT carries 7 data bytes on classical CAN), then in the first ODT of a list the DTO CTR
 * (mode DTO_CTR: the event's cycle counter, mod 256, counting every period) and the timestamp
 * (mode TIMESTAMP: the DAQ clock, 4 bytes of 1 us).  Overload: a DTO the transmitter does not
 * take is counted (daq_overloads) and the next DTO sent carries the MSB of its PID set
 * (OVERLOAD_MSB), so absolute ODT numbers stay below 0x7C; nothing blocks.
 *
 * PGM (flash programming; mc_xcp_pgm opens it, CONNECT then advertises PGM) is a mapping onto
 * the board's bootloader (mc_boot.h): every flash operation is the bootloader protocol's own
 * command run through mc_boot_command -- flash_begin, flash_write, flash_verify, flash_commit --
 * so the A/B banks, the read-back of every block, the CRC-32 before the commit record and the
 * boot of the newest valid bank are the same whichever protocol flashed.
 *  - Addresses (extension 0): the flash region as the Cortex-M3 board maps it, region byte r at
 *    XCP address MC_XCP_PGM_BASE + r (dsp_c/bsp/mps2_an385/mc_bsp.h: MC_BSP_FLASH_BASE); every
 *    board answers the same addresses (the A2L's SECTORs).  Sector k (GET_SECTOR_INFO, k = 0 for
 *    bank A, 1 for B; GET_PGM_PROCESSOR_INFO: MAX_SECTOR 2, absolute access mode only, sequential
 *    programming) is the bank's image file as it lies there: its 64-byte header
 *    (hil/image.py) in the last 64 bytes of the bank's record sector, the payload from the
 *    bank's image area on -- MC_XCP_PGM_SECTOR_START(k), MC_XCP_PGM_SECTOR_BYTES bytes.  The
 *    header is not programmed: it is the bootloader's flash_begin (target, version, length,
 *    CRC-32); the commit record is the bootloader's.  Only the bank that does not run may be
 *    programmed (bank A on a board that runs none): its GET_SECTOR_INFO answers
 *    CLEAR_SEQUENCE_NUMBER 0 and PROGRAM_SEQUENCE_NUMBER 1, the other bank's 0xFF and 0xFF
 *    (PROGRAM_CLEAR there: ERR_ACCESS_DENIED).  Mode 2
 *    (sector names) is not held: ERR_OUT_OF_RANGE.
 *  - PROGRAM_START: refused while a motion runs (the busy callback; ERR_GENERIC, nothing
 *    changes); answers COMM_MODE_PGM master block mode, MAX_CTO_PGM 8, MAX_BS_PGM
 *    MC_XCP_PGM_MAX_BS, MIN_ST_PGM 0, QUEUE_SIZE_PGM 0, and (re)starts the sequence.
 *  - PROGRAM_CLEAR (mode 0, absolute; else ERR_OUT_OF_RANGE) at the MTA: the MTA must be a
 *    sector's start (an address outside both sectors or inside one: ERR_OUT_OF_RANGE) and the
 *    range 1 .. MC_XCP_PGM_SECTOR_BYTES.  It takes the range; the erase itself is flash_begin's,
 *    run as soon as the header (the range's first 64 bytes) has been programmed and checked --
 *    before any payload byte is programmed.  The MTA is not moved.
 *  - PROGRAM (and PROGRAM_NEXT: master block mode as for DOWNLOAD, the count the rest of the
 *    block, ERR_SEQUENCE with the expected count on a mismatch; any other command drops an open
 *    block, its packets taken so far stay taken) at the MTA, which must continue
 *    where the last PROGRAM ended (else ERR_SEQUENCE) inside the cleared range and the image
 *    (else ERR_OUT_OF_RANGE: nothing taken, the bank's bytes unchanged).  The header's 64th byte
 *    runs flash_begin (a header that is not a good one -- magic, format, its CRC-32 -- or of
 *    another target: ERR_GENERIC; an image longer than the cleared range, or a packet whose
 *    bytes after the header pass the image's end: ERR_OUT_OF_RANGE; nothing erased either way);
 *    then every
 *    MC_BOOT_BLOCK payload bytes (and the last, shorter block) go to flash_write, retried
 *    MC_XCP_PGM_RETRIES times while its read-back differs (a flash fault: then ERR_GENERIC).  A
 *    PROGRAM of 0 bytes ends a segment: answered, nothing else.  A refused PROGRAM takes none of
 *    its bytes and leaves the MTA (a flash fault in the packet that also ended the header leaves
 *    the session flash_begin opened); a master may start again with PROGRAM_START: the bootloader
 *    resumes a session of the same header and takes again the blocks it holds with the same data
 *    (other data: ERR_GENERIC, the bootloader's conflict).  A copied PROGRAM frame: on SxI its
 *    CTR tells it (answered again, not taken); on CAN a copy of a standard PROGRAM is taken as
 *    the next bytes at the moved MTA -- the payload's CRC-32 then refuses the image at
 *    PROGRAM_VERIFY and PROGRAM_RESET, nothing committed -- and in block mode a copied
 *    PROGRAM_NEXT carries a count that is not the slave's (ERR_SEQUENCE).
 *  - PROGRAM_VERIFY: mode 0 runs flash_verify (the CRC-32 of the staged payload against the
 *    header's); mode 1 first compares the master's value (its CRC-32 of the payload, any
 *    verification type) with the header's.  No header taken, or a payload not complete:
 *    ERR_SEQUENCE; a CRC that differs: ERR_VERIFY; nothing committed either way.
 *  - PROGRAM_RESET: refused while a motion runs (ERR_GENERIC).  Once a header was taken it runs
 *    flash_commit (which reads the bank's CRC-32 once more before the record): its refusal is
 *    the answer (not verified: ERR_SEQUENCE, a CRC that differs: ERR_VERIFY) and nothing is
 *    committed or reset; then (or with nothing programmed) it answers and asks for the reset
 *    (mc_xcp_pgm_reset_due): the bootloader boots the newest valid bank, the new one.
 *  - No seed and key: GET_STATUS's resource protection shows nothing locked, and nothing is.
 *
 * Byte addressing (ADDRESS_GRANULARITY_BYTE), Intel byte order, MAX_CTO = MAX_DTO = 8 (XCP on
 * classical CAN, and the same packets on SxI); master block mode for DOWNLOAD (above), no
 * slave block mode, no interleaved mode.  SHORT_DOWNLOAD is not answered (ERR_CMD_UNKNOWN): its
 * 8-byte header leaves no data byte in an 8-byte CTO.
 *
 * XCP on SxI (the transport layer on a serial link, mc_xcp_sxi_*): each packet travels in a frame
 * of the A2L's XCP_ON_SxI HEADER_LEN_CTR_WORD CHECKSUM_WORD -- LEN (2 bytes, little-endian: the
 * packet's length), CTR (2 bytes: the sender's frame counter, mod 2**16), the packet, one fill
 * byte 0 when the packet's length is odd, then CHECKSUM: the sum mod 2**16 of every preceding byte
 * pair read as a little-endian word (header, packet, fill).  A receiver takes a frame whose LEN is
 * 1 .. MAX_CTO and whose checksum holds; anything else is a framing error and the bytes after it
 * start a new frame.  A frame start is recognisable by its first two bytes (mc_xcp_sxi_starts):
 * LEN's high byte is 0 -- what lets the bench protocol's COBS frames share the link (mc_fw.h).  On a C28x (16-bit addressable unit) the slave belongs on the
 * Cortex-M3 master core with the window in shared RAM.
 *
 * Portability as mc_proto.h: C99, no malloc, no globals; every input accepted (lengths checked
 * before every access; tests/test_calibration.py fuzzes it under UBSan + ASan with
 * dsp_c/host/mc_xcp_fuzz.c).
 */
#ifndef MC_XCP_H
#define MC_XCP_H

#include <stdint.h>

#include "mc_boot.h"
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
#define MC_XCP_CMD_DOWNLOAD_NEXT 0xEFu
#define MC_XCP_CMD_GET_DAQ_LIST_MODE 0xDFu
#define MC_XCP_CMD_SET_DAQ_PTR 0xE2u
#define MC_XCP_CMD_WRITE_DAQ 0xE1u
#define MC_XCP_CMD_SET_DAQ_LIST_MODE 0xE0u
#define MC_XCP_CMD_START_STOP_DAQ_LIST 0xDEu
#define MC_XCP_CMD_START_STOP_SYNCH 0xDDu
#define MC_XCP_CMD_GET_DAQ_CLOCK 0xDCu
#define MC_XCP_CMD_GET_DAQ_PROCESSOR_INFO 0xDAu
#define MC_XCP_CMD_GET_DAQ_RESOLUTION_INFO 0xD9u
#define MC_XCP_CMD_GET_DAQ_EVENT_INFO 0xD7u
#define MC_XCP_CMD_FREE_DAQ 0xD6u
#define MC_XCP_CMD_ALLOC_DAQ 0xD5u
#define MC_XCP_CMD_ALLOC_ODT 0xD4u
#define MC_XCP_CMD_ALLOC_ODT_ENTRY 0xD3u
#define MC_XCP_CMD_DTO_CTR_PROPERTIES 0xC5u
/* PGM (XCP part 2) */
#define MC_XCP_CMD_PROGRAM_START 0xD2u
#define MC_XCP_CMD_PROGRAM_CLEAR 0xD1u
#define MC_XCP_CMD_PROGRAM 0xD0u
#define MC_XCP_CMD_PROGRAM_RESET 0xCFu
#define MC_XCP_CMD_GET_PGM_PROCESSOR_INFO 0xCEu
#define MC_XCP_CMD_GET_SECTOR_INFO 0xCDu
#define MC_XCP_CMD_PROGRAM_NEXT 0xCAu
#define MC_XCP_CMD_PROGRAM_VERIFY 0xC8u
#define MC_XCP_PID_RES 0xFFu
#define MC_XCP_PID_ERR 0xFEu
#define MC_XCP_ERR_CMD_SYNCH 0x00u
#define MC_XCP_ERR_DAQ_ACTIVE 0x11u
#define MC_XCP_ERR_CMD_UNKNOWN 0x20u
#define MC_XCP_ERR_CMD_SYNTAX 0x21u
#define MC_XCP_ERR_OUT_OF_RANGE 0x22u
#define MC_XCP_ERR_WRITE_PROTECTED 0x23u
#define MC_XCP_ERR_ACCESS_DENIED 0x24u
#define MC_XCP_ERR_SEQUENCE 0x29u
#define MC_XCP_ERR_DAQ_CONFIG 0x2Au
#define MC_XCP_ERR_MEMORY_OVERFLOW 0x30u
#define MC_XCP_ERR_GENERIC 0x31u
#define MC_XCP_ERR_VERIFY 0x32u
#define MC_XCP_ERR_RESOURCE_TEMPORARY_NOT_ACCESSIBLE 0x33u
/** GET_ID's requested identification types that the slave answers: ASCII text, the A2L's name
 * (without path and extension), the EPK */
#define MC_XCP_ID_ASCII 0u
#define MC_XCP_ID_A2L_NAME 1u
#define MC_XCP_ID_EPK 5u
/** The identification's strings (above): the EPK, the A2L's name, then event e's name */
#define MC_XCP_IDS_EPK 0u
#define MC_XCP_IDS_A2L_NAME 1u
#define MC_XCP_IDS_EVENT0 2u
/** CONNECT's RESOURCE byte: calibration and paging (CAL/PAG, bit 0) */
#define MC_XCP_RESOURCE_CAL_PAG 0x01u
#define MC_XCP_RESOURCE_DAQ 0x04u
#define MC_XCP_RESOURCE_PGM 0x10u
/** DAQ list mode bits (SET_DAQ_LIST_MODE, GET_DAQ_LIST_MODE) */
#define MC_XCP_DAQ_MODE_SELECTED 0x01u
#define MC_XCP_DAQ_MODE_DTO_CTR 0x08u
#define MC_XCP_DAQ_MODE_TIMESTAMP 0x10u
#define MC_XCP_DAQ_MODE_RUNNING 0x40u
/** GET_STATUS session status: a DAQ list runs */
#define MC_XCP_SESSION_DAQ_RUNNING 0x40u
/** The MSB of a DTO's PID: DTOs were lost before this one (OVERLOAD_MSB) */
#define MC_XCP_PID_OVERLOAD 0x80u

/** DAQ pools (the slave's RAM: no malloc).  Absolute ODT numbers are 0 .. MC_XCP_DAQ_ODTS - 1,
 * below 0x7C with the overload in the PID's MSB. */
#ifndef MC_XCP_DAQ_LISTS
#define MC_XCP_DAQ_LISTS 4u
#endif
#ifndef MC_XCP_DAQ_ODTS
#define MC_XCP_DAQ_ODTS 32u
#endif
#ifndef MC_XCP_DAQ_ENTRIES
#define MC_XCP_DAQ_ENTRIES 128u
#endif
/** Event channels: 0, the velocity loop (mc_fw_control_step).  The current loop runs in the
 * FPGA: no DSP event. */
#define MC_XCP_DAQ_EVENTS 1u
#define MC_XCP_EVENT_VELOCITY_LOOP 0u
/** The event channels' names in channel order, NUL-separated (the identification's strings after
 * the A2L's name; the A2L's EVENT names: hil/a2l.py reads this line) */
#define MC_XCP_EVENT_NAMES "velocity loop"
/** Bytes of the DTO timestamp (1 us ticks of the DAQ clock, the low bits of the board's time) */
#define MC_XCP_TIMESTAMP_SIZE 4u
/** Largest ODT entry: one DTO's bytes after its PID */
#define MC_XCP_ODT_ENTRY_MAX (MC_XCP_MAX_DTO - 1u)

/** XCP on SxI: header (LEN, CTR: 2 bytes each), checksum (2 bytes), and the largest frame */
#define MC_XCP_SXI_HEADER 4u
#define MC_XCP_SXI_CHECKSUM 2u
#define MC_XCP_SXI_MAX (MC_XCP_SXI_HEADER + MC_XCP_MAX_CTO + 1u + MC_XCP_SXI_CHECKSUM)

/** The write granularity of the calibration range: whole int64 codes. */
#define MC_XCP_WORD 8u
/** Bytes one staged write may hold (a larger one: ERR_MEMORY_OVERFLOW, nothing written). */
#ifndef MC_XCP_STAGE_MAX
#define MC_XCP_STAGE_MAX 256u
#endif
/** Master block mode: packets of one block (GET_COMM_MODE_INFO's MAX_BS), and so its bytes.  40
 * packets of 6 bytes: 240 = 30 codes, a whole number of words (pyxcp's push cuts a longer write
 * into blocks of MAX_BS * 6 bytes, so each starts on a word) within the stage. */
#define MC_XCP_MAX_BS 40u
#define MC_XCP_BLOCK_MAX (MC_XCP_MAX_BS * (MC_XCP_MAX_CTO - 2u))
/** COMM_MODE_BASIC: GET_COMM_MODE_INFO has more; COMM_MODE_OPTIONAL: master block mode */
#define MC_XCP_COMM_MODE_OPTIONAL 0x80u
#define MC_XCP_MASTER_BLOCK_MODE 0x01u

/** PGM (above): the flash region's XCP address (the Cortex-M3 board's MC_BSP_FLASH_BASE), the
 * image header, sector k's start and bytes (the image file in bank k), and master block mode's
 * packets (MAX_BS_PGM: a block's count fits PROGRAM's byte). */
#define MC_XCP_PGM_BASE UINT32_C(0x21000000)
#define MC_XCP_PGM_HEADER 64u
#define MC_XCP_PGM_SECTORS 2u
#define MC_XCP_PGM_SECTOR0 (MC_XCP_PGM_BASE + MC_BOOT_SECTOR - MC_XCP_PGM_HEADER)
#define MC_XCP_PGM_SECTOR_START(k) (MC_XCP_PGM_SECTOR0 + (k) * MC_BOOT_BANK_STRIDE)
#define MC_XCP_PGM_SECTOR_BYTES (MC_XCP_PGM_HEADER + MC_BOOT_BANK_BYTES)
#define MC_XCP_PGM_MAX_BS 42u
#define MC_XCP_PGM_RETRIES 3u
/** GET_SECTOR_INFO's sequence numbers of the bank that runs (not to be programmed) */
#define MC_XCP_PGM_SEQ_NONE 0xFFu

/** PGM's busy test: nonzero while PROGRAM_START and PROGRAM_RESET must be refused (a motion runs). */
typedef uint32_t (*mc_xcp_busy_fn)(void *ctx);
/** PGM's record of each bootloader command it ran: cmd (MC_PROTO_CMD_FLASH_*), its MC_PROTO_ERR_*
 * code, request q and response p (the firmware's event log, as for the bench protocol's). */
typedef void (*mc_xcp_pgm_log_fn)(void *ctx, uint32_t cmd, uint32_t err, const mc_proto_byte_t *q,
                                  const mc_proto_byte_t *p);

/** The write callback: words bytes[0 .. n) for window offsets [off, off + n) (off and n whole
 * words inside the calibration range).  Checks and applies all or nothing; returns 0, or the
 * MC_XCP_ERR_* code of the refusal (then nothing changed). */
typedef uint32_t (*mc_xcp_write_fn)(void *ctx, uint32_t off, const unsigned char *bytes, uint32_t n);

/** The DTO transmitter: queue dto[0 .. n) (n <= MC_XCP_MAX_DTO) on the slave's CAN id; returns 1
 * when queued, 0 when the queue is full (the DTO is lost: counted, never waited for). */
typedef uint32_t (*mc_xcp_dto_fn)(void *ctx, const mc_proto_byte_t *dto, uint32_t n);
/** The DAQ clock now, in 1 us ticks (GET_DAQ_CLOCK; the timestamps mc_xcp_daq_event is given). */
typedef uint32_t (*mc_xcp_clock_fn)(void *ctx);

typedef struct {
    uint32_t off;    /**< byte offset in the window, or in the identification (id = 1) */
    uint32_t size;   /**< bytes, 0: empty (as allocated) */
    uint32_t id;
} mc_xcp_odt_entry_t;

typedef struct {
    uint32_t first_entry, n_entries;
} mc_xcp_odt_t;

typedef struct {
    uint32_t first_odt, n_odts; /**< first_odt: the list's FIRST_PID */
    uint32_t mode;              /**< MC_XCP_DAQ_MODE_DTO_CTR | _TIMESTAMP as set */
    uint32_t event;             /**< event channel, MC_XCP_DAQ_EVENTS: none set yet */
    uint32_t prescaler, priority, presc_count;
    uint32_t selected, running;
} mc_xcp_daq_list_t;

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
    uint32_t block_left; /**< bytes the open block still expects (DOWNLOAD_NEXT), 0: none */
    /* the completing DOWNLOAD of the last write applied (a repeat of it is not applied again) */
    uint32_t done_addr, done_n; /**< its XCP address and bytes, done_n 0: none */
    unsigned char done[MC_XCP_MAX_CTO];
    /* the last command frame on SxI (mc_xcp_command_ctr): its CTR, packet and answer */
    uint32_t rec_ctr, rec_n, rec_res_n; /**< rec_n 0: none (a command came without a CTR) */
    unsigned char rec_cto[MC_XCP_MAX_CTO], rec_res[MC_XCP_MAX_CTO];
    /* identification (GET_ID, the EPK): read-only bytes id[0 .. id_size) at XCP address id_addr */
    const char *id;
    uint32_t id_size, id_addr;
    /* DAQ (mc_xcp_daq_io; dto 0: no DAQ) */
    mc_xcp_dto_fn dto;
    mc_xcp_clock_fn clock;
    void *daq_ctx;
    uint32_t ev_cycle[MC_XCP_DAQ_EVENTS], ev_unit[MC_XCP_DAQ_EVENTS]; /**< GET_DAQ_EVENT_INFO's */
    uint32_t ev_ctr[MC_XCP_DAQ_EVENTS]; /**< periods of each event so far (the DTO CTR, mod 256) */
    uint32_t daq_seq;                   /**< 0 freed, 1 lists, 2 ODTs, 3 entries allocated */
    uint32_t n_lists, n_odts, n_entries;
    uint32_t ptr_list, ptr_odt, ptr_entry, ptr_valid; /**< the DAQ pointer (SET_DAQ_PTR) */
    mc_xcp_daq_list_t list[MC_XCP_DAQ_LISTS];
    mc_xcp_odt_t odt[MC_XCP_DAQ_ODTS];
    mc_xcp_odt_entry_t entry[MC_XCP_DAQ_ENTRIES];
    uint32_t overload_pending; /**< a DTO was lost: the next one sent carries the PID's MSB */
    uint32_t daq_overloads;    /**< DTOs lost to a full transmit queue since mc_xcp_init */
    uint32_t daq_dtos;         /**< DTOs queued since mc_xcp_init */
    /* PGM (mc_xcp_pgm; boot 0: no PGM) */
    mc_boot_t *boot;
    mc_xcp_busy_fn busy;
    mc_xcp_pgm_log_fn pgm_log;
    void *pgm_ctx;
    uint32_t pgm_state;     /**< 0 none, 1 started, 2 cleared, 3 header taken (a bootloader session) */
    uint32_t pgm_sector;    /**< the sector cleared */
    uint32_t pgm_clear;     /**< bytes cleared from its start */
    uint32_t pgm_n;         /**< bytes of the image file taken (header, then payload) */
    uint32_t pgm_length;    /**< the header's payload length (state 3) */
    uint32_t pgm_crc32;     /**< the header's payload CRC-32 (state 3) */
    uint32_t pgm_block_left; /**< bytes the open PROGRAM block still expects, 0: none */
    uint32_t pgm_reset;     /**< PROGRAM_RESET answered: the caller resets the board */
    unsigned char pgm_hdr[MC_XCP_PGM_HEADER];
    unsigned char pgm_blk[MC_BOOT_BLOCK]; /**< the payload block being gathered */
} mc_xcp_t;

/** Disconnected, the window mem[0 .. size) at XCP address base, read-only (no calibration), no
 * identification. */
void mc_xcp_init(mc_xcp_t *x, const void *mem, uint32_t size, uint32_t base);
/** Open window bytes [wr_off, wr_off + wr_size) for DOWNLOAD through write(ctx, ...); the range
 * is clipped to the window and to whole words.  CONNECT then advertises CAL/PAG. */
void mc_xcp_calibration(mc_xcp_t *x, uint32_t wr_off, uint32_t wr_size, mc_xcp_write_fn write, void *ctx);
/** The identification id[0 .. size) (NUL-terminated strings: the EPK, the A2L's name, the event
 * names; a last one may lack its NUL), readable at XCP address addr and named by GET_ID and
 * GET_DAQ_EVENT_INFO; it should not overlap the window (where it does, the window is read). */
void mc_xcp_identification(mc_xcp_t *x, const char *id, uint32_t size, uint32_t addr);
/** Open DAQ: DTOs go to dto(ctx, ...), GET_DAQ_CLOCK reads clock(ctx); CONNECT then advertises
 * DAQ.  Frees any DAQ configuration. */
void mc_xcp_daq_io(mc_xcp_t *x, mc_xcp_dto_fn dto, mc_xcp_clock_fn clock, void *ctx);
/** The period of event channel `event` in ns (GET_DAQ_EVENT_INFO's cycle and unit: the finest
 * unit whose cycle is a whole number up to 255, else the first whose cycle fits a byte,
 * rounded half up; hil/a2l.py writes the A2L's EVENT by the same rule).  0: not cyclic. */
void mc_xcp_daq_event_period(mc_xcp_t *x, uint32_t event, uint64_t period_ns_num, uint64_t period_ns_den);
/** One period of event channel `event` (the firmware's step, after its computation): samples and
 * sends every ODT of every running list on it; timestamp: the DAQ clock now (1 us ticks). */
void mc_xcp_daq_event(mc_xcp_t *x, uint32_t event, uint32_t timestamp);
/** Open PGM on bootloader boot (after mc_boot_init): PROGRAM_START and PROGRAM_RESET are refused
 * while busy(ctx) is nonzero; log(ctx, ...) (0: none) after each bootloader command.  CONNECT
 * then advertises PGM. */
void mc_xcp_pgm(mc_xcp_t *x, mc_boot_t *boot, mc_xcp_busy_fn busy, mc_xcp_pgm_log_fn log, void *ctx);
/** 1 once after a PROGRAM_RESET was answered: the caller resets the board when the answer is out. */
uint32_t mc_xcp_pgm_reset_due(mc_xcp_t *x);
/** One command packet cto[0 .. n) (n <= 8 on CAN): writes the response to res (room for
 * MC_XCP_MAX_CTO bytes) and returns its length, 0 for no response (any command but CONNECT
 * while disconnected, or an empty packet). */
uint32_t mc_xcp_command(mc_xcp_t *x, const mc_proto_byte_t *cto, uint32_t n, mc_proto_byte_t *res);
/** The same for a packet whose transport counts its frames (XCP on SxI: the frame's CTR): a
 * frame with the previous one's CTR and bytes is that frame again -- answered as it was (the
 * same bytes, or nothing) and not executed; CONNECT always executes.  mc_xcp_command forgets
 * the previous frame (a CAN command in between). */
uint32_t mc_xcp_command_ctr(mc_xcp_t *x, uint32_t ctr, const mc_proto_byte_t *cto, uint32_t n,
                            mc_proto_byte_t *res);

/* --- XCP on SxI: the frame (see above) ----------------------------------------------------- */

/** The frame of packet pkt[0 .. n) (1 <= n <= MC_XCP_MAX_CTO) with counter ctr into out (room for
 * MC_XCP_SXI_MAX bytes); returns its length, 0 for an n out of range. */
uint32_t mc_xcp_sxi_frame(uint32_t ctr, const mc_proto_byte_t *pkt, uint32_t n, mc_proto_byte_t *out);
/** 1 when the bytes b0, b1 can begin a frame (LEN 1 .. MC_XCP_MAX_CTO: its high byte 0). */
uint32_t mc_xcp_sxi_starts(uint32_t b0, uint32_t b1);

/** Streaming receiver of one frame at a time. */
typedef struct {
    mc_proto_byte_t buf[MC_XCP_SXI_MAX];
    uint32_t len; /**< bytes of the frame so far, 0: between frames */
} mc_xcp_sxi_rx_t;

void mc_xcp_sxi_rx_reset(mc_xcp_sxi_rx_t *rx);
/** Feed one byte.  Returns 1 when a frame ended with a good checksum (its packet at rx->buf +
 * MC_XCP_SXI_HEADER, of *n bytes; the counter in *ctr), -1 when it ended as a framing error (a LEN
 * out of range: at once; a bad checksum), 0 otherwise.  After 1 or -1 the receiver is between
 * frames. */
int32_t mc_xcp_sxi_rx_byte(mc_xcp_sxi_rx_t *rx, mc_proto_byte_t b, uint32_t *n, uint32_t *ctr);

#ifdef __cplusplus
}
#endif

#endif /* MC_XCP_H */
