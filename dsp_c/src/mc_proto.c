/*
 * mc_proto.c -- link layers of the bench protocol (see mc_proto.h).
 */
#include "mc_proto.h"

uint16_t mc_proto_crc16(const mc_proto_byte_t *d, uint32_t n, uint16_t crc)
{
    uint32_t c = crc, i, k;
    for (i = 0; i < n; i++) {
        c ^= (uint32_t)(d[i] & 0xFFu) << 8;
        for (k = 0; k < 8u; k++) {
            c = (c & 0x8000u) ? ((c << 1) ^ 0x1021u) : (c << 1);
        }
        c &= 0xFFFFu;
    }
    return (uint16_t)c;
}

uint32_t mc_proto_crc32_update(uint32_t state, const mc_proto_byte_t *d, uint32_t n)
{
    uint32_t c = state, i, k;
    for (i = 0; i < n; i++) {
        c ^= (uint32_t)(d[i] & 0xFFu);
        for (k = 0; k < 8u; k++) {
            c = (c & 1u) ? ((c >> 1) ^ UINT32_C(0xEDB88320)) : (c >> 1);
        }
    }
    return c;
}

uint32_t mc_proto_seal(mc_proto_byte_t *pkt, uint32_t n)
{
    uint32_t crc = mc_proto_crc16(pkt, n, 0xFFFFu);
    pkt[n] = (mc_proto_byte_t)((crc >> 8) & 0xFFu);
    pkt[n + 1u] = (mc_proto_byte_t)(crc & 0xFFu);
    return n + 2u;
}

int32_t mc_proto_check(const mc_proto_byte_t *pkt, uint32_t n)
{
    if (n < MC_PROTO_REQ_HEADER + MC_PROTO_CRC_SIZE || n > MC_PROTO_MAX_PACKET) {
        return -1;
    }
    return mc_proto_crc16(pkt, n, 0xFFFFu) == 0u ? 0 : -2;
}

uint32_t mc_proto_cobs_encode(const mc_proto_byte_t *in, uint32_t n, mc_proto_byte_t *out, uint32_t out_max)
{
    uint32_t code_pos = 0, o = 1, i, code = 1;
    if (out_max < 2u) {
        return 0;
    }
    for (i = 0; i < n; i++) {
        uint32_t b = (uint32_t)(in[i] & 0xFFu);
        if (o + 2u > out_max) { /* room for this byte or a new code, and the delimiter */
            return 0;
        }
        if (b == 0u) {
            out[code_pos] = (mc_proto_byte_t)code;
            code_pos = o++;
            code = 1;
        } else {
            out[o++] = (mc_proto_byte_t)b;
            code++;
            if (code == 0xFFu) {
                out[code_pos] = (mc_proto_byte_t)code;
                code_pos = o++;
                code = 1;
            }
        }
    }
    if (o + 1u > out_max) {
        return 0;
    }
    out[code_pos] = (mc_proto_byte_t)code;
    out[o++] = 0;
    return o;
}

int32_t mc_proto_cobs_decode(const mc_proto_byte_t *in, uint32_t n, mc_proto_byte_t *out, uint32_t out_max)
{
    uint32_t i = 0, o = 0, j;
    while (i < n) {
        uint32_t code = (uint32_t)(in[i] & 0xFFu), end;
        if (code == 0u) {
            return -1;
        }
        end = i + code;
        if (end > n) {
            return -1;
        }
        for (j = i + 1u; j < end; j++) {
            if ((in[j] & 0xFFu) == 0u || o >= out_max) {
                return -1;
            }
            out[o++] = in[j];
        }
        i = end;
        if (code != 0xFFu && i < n) {
            if (o >= out_max) {
                return -1;
            }
            out[o++] = 0;
        }
    }
    return (int32_t)o;
}

void mc_proto_cobs_rx_reset(mc_proto_cobs_rx_t *rx)
{
    rx->len = 0;
    rx->overflow = 0;
}

int32_t mc_proto_cobs_rx_byte(mc_proto_cobs_rx_t *rx, mc_proto_byte_t b, mc_proto_byte_t *pkt,
                              uint32_t *pkt_len)
{
    if ((b & 0xFFu) == 0u) {
        int32_t r = 0;
        if (rx->overflow) {
            r = -1;
        } else if (rx->len > 0u) {
            int32_t m = mc_proto_cobs_decode(rx->buf, rx->len, pkt, MC_PROTO_COBS_MAX);
            if (m < 0) {
                r = -1;
            } else {
                *pkt_len = (uint32_t)m;
                r = 1;
            }
        }
        mc_proto_cobs_rx_reset(rx);
        return r;
    }
    if (rx->len >= MC_PROTO_COBS_MAX) {
        rx->overflow = 1;
    } else {
        rx->buf[rx->len++] = (mc_proto_byte_t)(b & 0xFFu);
    }
    return 0;
}

void mc_proto_can_rx_reset(mc_proto_can_rx_t *rx)
{
    rx->len = 0;
    rx->need = 0;
    rx->sn = 0;
}

int32_t mc_proto_can_rx_frame(mc_proto_can_rx_t *rx, const mc_proto_byte_t *d, uint32_t dlc)
{
    uint32_t pci, i;
    if (dlc == 0u || dlc > 8u) {
        rx->need = 0;
        return -1;
    }
    pci = (uint32_t)(d[0] & 0xF0u) >> 4;
    if (pci == 0u) {
        uint32_t n = (uint32_t)(d[0] & 0x0Fu);
        int32_t broke = rx->need != 0u;
        rx->need = 0;
        if (n == 0u || n > 7u || dlc < 1u + n) {
            return -1;
        }
        for (i = 0; i < n; i++) {
            rx->buf[i] = d[1u + i];
        }
        rx->len = n;
        (void)broke; /* a single frame in the middle drops the partial packet; the new one counts */
        return 1;
    }
    if (pci == 1u) {
        uint32_t n;
        if (dlc < 8u) {
            rx->need = 0;
            return -1;
        }
        n = ((uint32_t)(d[0] & 0x0Fu) << 8) | (uint32_t)(d[1] & 0xFFu);
        if (n < 8u || n > MC_PROTO_MAX_PACKET) {
            rx->need = 0;
            return -1;
        }
        for (i = 0; i < 6u; i++) {
            rx->buf[i] = d[2u + i];
        }
        rx->len = 6;
        rx->need = n;
        rx->sn = 1;
        return 0;
    }
    if (pci == 2u && rx->need != 0u) {
        uint32_t take = rx->need - rx->len;
        if (take > 7u) {
            take = 7u;
        }
        if ((uint32_t)(d[0] & 0x0Fu) != rx->sn || dlc < 1u + take) {
            rx->need = 0;
            return -1;
        }
        for (i = 0; i < take; i++) {
            rx->buf[rx->len++] = d[1u + i];
        }
        rx->sn = (rx->sn + 1u) & 0x0Fu;
        if (rx->len >= rx->need) {
            rx->need = 0;
            return 1;
        }
        return 0;
    }
    rx->need = 0;
    return -1;
}

uint32_t mc_proto_can_frames(uint32_t n)
{
    if (n == 0u) {
        return 0;
    }
    return n <= 7u ? 1u : 1u + (n - 6u + 6u) / 7u;
}

uint32_t mc_proto_can_segment(const mc_proto_byte_t *pkt, uint32_t n, uint32_t k, mc_proto_byte_t frame[8])
{
    uint32_t i, pos, take;
    if (n == 0u || n > 0xFFFu) {
        return 0;
    }
    if (n <= 7u) {
        if (k != 0u) {
            return 0;
        }
        frame[0] = (mc_proto_byte_t)n;
        for (i = 0; i < n; i++) {
            frame[1u + i] = pkt[i];
        }
        return n + 1u;
    }
    if (k == 0u) {
        frame[0] = (mc_proto_byte_t)(0x10u | (n >> 8));
        frame[1] = (mc_proto_byte_t)(n & 0xFFu);
        for (i = 0; i < 6u; i++) {
            frame[2u + i] = pkt[i];
        }
        return 8u;
    }
    pos = 6u + (k - 1u) * 7u;
    if (pos >= n) {
        return 0;
    }
    take = n - pos < 7u ? n - pos : 7u;
    frame[0] = (mc_proto_byte_t)(0x20u | (k & 0x0Fu));
    for (i = 0; i < take; i++) {
        frame[1u + i] = pkt[pos + i];
    }
    return take + 1u;
}
