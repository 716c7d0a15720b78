/*
 * mc_proto.h -- the link layers of the bench protocol, board side: CRC-16/CCITT-FALSE and
 * CRC-32, COBS framing (RS485), ISO-15765-like segmentation (CAN), little-endian field
 * access.  Python twin: hil/protocol.py; definition: hil/protocol.toml (codes and offsets
 * in the generated mc_proto_defs.h).
 *
 * Portability as mc_fix.h: C99, fixed-width types, no malloc, no globals (the CRC table is
 * const), nothing that depends on the width of `int`.  Bytes are uint_least8_t holding
 * 0..255 (the C28x has 16-bit chars and no uint8_t); every store masks to 8 bits.
 *
 * Every decoder accepts any input: lengths are checked before every access, malformed
 * input returns an error code and leaves the decoder ready for the next frame (checked
 * under UBSan + ASan by tests/test_hil_fuzz.py with dsp_c/host/mc_proto_fuzz.c).
 */
#ifndef MC_PROTO_H
#define MC_PROTO_H

#include <stdint.h>

#include "mc_proto_defs.h"

#ifdef __cplusplus
extern "C" {
#endif

typedef uint_least8_t mc_proto_byte_t;

/** Largest COBS frame of a packet (without the delimiter). */
#define MC_PROTO_COBS_MAX (MC_PROTO_MAX_PACKET + MC_PROTO_MAX_PACKET / 254u + 2u)

/** CRC-16/CCITT-FALSE of n bytes continuing from crc (start with 0xFFFF). */
uint16_t mc_proto_crc16(const mc_proto_byte_t *d, uint32_t n, uint16_t crc);
/** CRC-32 (IEEE, as zlib) running state: start with 0xFFFFFFFF, finish with ~state. */
uint32_t mc_proto_crc32_update(uint32_t state, const mc_proto_byte_t *d, uint32_t n);

/** Append the CRC-16 (big-endian) to pkt[0..n) (pkt has room for 2 more); returns n + 2. */
uint32_t mc_proto_seal(mc_proto_byte_t *pkt, uint32_t n);
/** 0 when pkt[0..n) is a packet of valid length with a good CRC; -1 bad length, -2 bad CRC. */
int32_t mc_proto_check(const mc_proto_byte_t *pkt, uint32_t n);

/** COBS-encode in[0..n) followed by the 0x00 delimiter into out[0..out_max);
 * returns the frame length, 0 when it does not fit. */
uint32_t mc_proto_cobs_encode(const mc_proto_byte_t *in, uint32_t n, mc_proto_byte_t *out, uint32_t out_max);
/** Decode one COBS frame (no delimiter) into out[0..out_max); returns the length,
 * or -1 when the frame is malformed or does not fit. */
int32_t mc_proto_cobs_decode(const mc_proto_byte_t *in, uint32_t n, mc_proto_byte_t *out, uint32_t out_max);

/** Streaming COBS receiver. */
typedef struct {
    mc_proto_byte_t buf[MC_PROTO_COBS_MAX];
    uint32_t len;
    int32_t overflow;
} mc_proto_cobs_rx_t;

void mc_proto_cobs_rx_reset(mc_proto_cobs_rx_t *rx);
/** Feed one byte.  Returns 1 when a frame ended and decoded into pkt (length *pkt_len,
 * pkt has room for MC_PROTO_COBS_MAX bytes), -1 when a frame ended malformed or too long,
 * 0 otherwise. */
int32_t mc_proto_cobs_rx_byte(mc_proto_cobs_rx_t *rx, mc_proto_byte_t b, mc_proto_byte_t *pkt,
                              uint32_t *pkt_len);

/** CAN reassembler (classical frames, <= 8 data bytes). */
typedef struct {
    mc_proto_byte_t buf[MC_PROTO_MAX_PACKET];
    uint32_t len;
    uint32_t need; /**< 0: idle */
    uint32_t sn;
} mc_proto_can_rx_t;

void mc_proto_can_rx_reset(mc_proto_can_rx_t *rx);
/** Feed one frame's data field.  Returns 1 when a packet completed (rx->buf, rx->len),
 * -1 when the frame is malformed or breaks the sequence (the partial packet is dropped),
 * 0 otherwise. */
int32_t mc_proto_can_rx_frame(mc_proto_can_rx_t *rx, const mc_proto_byte_t *d, uint32_t dlc);
/** Number of CAN frames carrying an n-byte packet. */
uint32_t mc_proto_can_frames(uint32_t n);
/** Data field of frame k (0-based) of pkt[0..n) into frame[0..8); returns its DLC (0 when
 * k is past the end or n is 0 or > 4095). */
uint32_t mc_proto_can_segment(const mc_proto_byte_t *pkt, uint32_t n, uint32_t k, mc_proto_byte_t frame[8]);

/* --- little-endian fields -------------------------------------------------------- */

static inline uint32_t mc_proto_get_u8(const mc_proto_byte_t *p)
{
    return (uint32_t)(p[0] & 0xFFu);
}
static inline uint32_t mc_proto_get_u16(const mc_proto_byte_t *p)
{
    return (uint32_t)(p[0] & 0xFFu) | ((uint32_t)(p[1] & 0xFFu) << 8);
}
static inline uint32_t mc_proto_get_u32(const mc_proto_byte_t *p)
{
    return mc_proto_get_u16(p) | (mc_proto_get_u16(p + 2) << 16);
}
static inline uint64_t mc_proto_get_u64(const mc_proto_byte_t *p)
{
    return (uint64_t)mc_proto_get_u32(p) | ((uint64_t)mc_proto_get_u32(p + 4) << 32);
}
/** Two's complement u64 -> int64 without implementation-defined conversion. */
static inline int64_t mc_proto_u64_to_i64(uint64_t u)
{
    return u <= (uint64_t)INT64_MAX ? (int64_t)u : -(int64_t)(~u) - 1;
}
static inline int64_t mc_proto_get_i64(const mc_proto_byte_t *p)
{
    return mc_proto_u64_to_i64(mc_proto_get_u64(p));
}
static inline void mc_proto_put_u8(mc_proto_byte_t *p, uint32_t v)
{
    p[0] = (mc_proto_byte_t)(v & 0xFFu);
}
static inline void mc_proto_put_u16(mc_proto_byte_t *p, uint32_t v)
{
    p[0] = (mc_proto_byte_t)(v & 0xFFu);
    p[1] = (mc_proto_byte_t)((v >> 8) & 0xFFu);
}
static inline void mc_proto_put_u32(mc_proto_byte_t *p, uint32_t v)
{
    mc_proto_put_u16(p, v & 0xFFFFu);
    mc_proto_put_u16(p + 2, v >> 16);
}
static inline void mc_proto_put_u64(mc_proto_byte_t *p, uint64_t v)
{
    mc_proto_put_u32(p, (uint32_t)(v & 0xFFFFFFFFu));
    mc_proto_put_u32(p + 4, (uint32_t)(v >> 32));
}
static inline void mc_proto_put_i64(mc_proto_byte_t *p, int64_t v)
{
    mc_proto_put_u64(p, (uint64_t)v); /* int64 -> uint64 is defined (mod 2**64) */
}
static inline void mc_proto_put_i32(mc_proto_byte_t *p, int32_t v)
{
    mc_proto_put_u32(p, (uint32_t)v);
}
static inline int32_t mc_proto_get_i32(const mc_proto_byte_t *p)
{
    uint32_t u = mc_proto_get_u32(p);
    return u <= (uint32_t)INT32_MAX ? (int32_t)u : -(int32_t)(~u) - 1;
}

#ifdef __cplusplus
}
#endif

#endif /* MC_PROTO_H */
