/*
 * mc_proto_fuzz.c -- host-only runner that feeds frames from a file into the board's
 * decoders and command handlers, built with -fsanitize=undefined,address by
 * tests/test_hil_fuzz.py (any memory error or UB aborts the run with a report):
 *
 *     mc_proto_fuzz FRAMES.bin
 *
 * FRAMES.bin: records of [u16 LE length][bytes].  Each record goes
 *   1. through mc_proto_cobs_decode and mc_proto_check as it is;
 *   2. into the firmware's RS485 receiver, followed by a 0x00 delimiter;
 *   3. into the firmware's CAN receiver, cut into 8-byte frames (the first byte of each
 *      record also picks the DLC of the last frame);
 *   4. re-sealed with a correct CRC-16 (when 5..max_packet bytes long) straight into the
 *      command dispatcher, so the handlers see arbitrary payloads, not just CRC failures.
 * Every 16 records the control loop runs 64 steps (captures fill and complete).
 * Prints "records N tx_bytes B tx_frames F resets R" on success.
 */
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>

#include "mc_fw.h"
#include "mc_fw_hal.h"

typedef struct {
    uint64_t t_us;
    uint64_t tx_bytes, tx_frames, resets;
} fuzz_hal_t;

uint32_t mc_fw_hal_uart_tx(void *hal, const mc_proto_byte_t *d, uint32_t n)
{
    fuzz_hal_t *h = (fuzz_hal_t *)hal;
    uint32_t i;
    for (i = 0; i < n; i++) {
        h->tx_bytes += (uint64_t)(d[i] & 0xFFu) * 0u + 1u; /* read every byte (ASan checks it) */
    }
    return 1u;
}

uint32_t mc_fw_hal_can_tx(void *hal, uint32_t id, const mc_proto_byte_t *d, uint32_t dlc)
{
    fuzz_hal_t *h = (fuzz_hal_t *)hal;
    uint32_t i, s = id;
    for (i = 0; i < dlc; i++) {
        s += (uint32_t)(d[i] & 0xFFu);
    }
    h->tx_frames += 1u + (uint64_t)(s & 0u);
    return 1u;
}

uint64_t mc_fw_hal_time_us(void *hal)
{
    return ((fuzz_hal_t *)hal)->t_us;
}

void mc_fw_hal_reset(void *hal)
{
    ((fuzz_hal_t *)hal)->resets++; /* the runner keeps going: the next records reach the same state */
}

static mc_fw_t fw; /* large: static storage, not the stack */
static mc_proto_byte_t rec[65536 + 8];
static mc_proto_byte_t dec[65536 + 8];

int main(int argc, char **argv)
{
    fuzz_hal_t hal = { 0, 0, 0, 0 };
    FILE *f;
    uint64_t n_rec = 0;
    int64_t theta = 0, omega = 0;
    if (argc != 2) {
        fprintf(stderr, "usage: mc_proto_fuzz FRAMES.bin\n");
        return 2;
    }
    f = fopen(argv[1], "rb");
    if (f == NULL) {
        fprintf(stderr, "mc_proto_fuzz: cannot open %s\n", argv[1]);
        return 2;
    }
    mc_fw_init(&fw, &hal, MC_PROTO_NODE_DEFAULT, 10000u);
    for (;;) {
        unsigned char lenb[2];
        uint32_t n, i, k;
        mc_proto_byte_t zero = 0;
        if (fread(lenb, 1, 2, f) != 2) {
            break;
        }
        n = (uint32_t)lenb[0] | ((uint32_t)lenb[1] << 8);
        for (i = 0; i < n; i++) {
            int c = fgetc(f);
            if (c == EOF) {
                fprintf(stderr, "mc_proto_fuzz: truncated record\n");
                return 2;
            }
            rec[i] = (mc_proto_byte_t)((unsigned)c & 0xFFu);
        }
        /* 1 */
        (void)mc_proto_cobs_decode(rec, n, dec, (uint32_t)sizeof dec);
        (void)mc_proto_check(rec, n);
        /* 2 */
        mc_fw_rx_uart(&fw, rec, n);
        mc_fw_rx_uart(&fw, &zero, 1u);
        /* 3 */
        for (k = 0; k < n; k += 8u) {
            uint32_t dlc = n - k < 8u ? n - k : 8u;
            if (n > 0u && k + 8u >= n) {
                dlc = dlc < ((uint32_t)rec[0] & 7u) + 1u ? dlc : ((uint32_t)rec[0] & 7u) + 1u;
            }
            mc_fw_rx_can(&fw, MC_PROTO_CAN_REQUEST_BASE + fw.node, rec + k, dlc);
        }
        /* 4 */
        if (n >= MC_PROTO_REQ_HEADER + MC_PROTO_CRC_SIZE && n <= MC_PROTO_MAX_PACKET) {
            rec[0] = (mc_proto_byte_t)fw.node;
            (void)mc_proto_seal(rec, n - MC_PROTO_CRC_SIZE);
            mc_fw_handle_packet(&fw, (uint32_t)(n & 1u), rec, n);
        }
        n_rec++;
        if ((n_rec & 15u) == 0u) {
            for (i = 0; i < 64u; i++) {
                hal.t_us += 100u;
                omega += (int64_t)((n_rec * 2654435761u) & 0xFFFFFu) - 0x80000;
                omega = omega > INT32_MAX ? 0 : (omega < -INT32_MAX ? 0 : omega); /* valid omega codes */
                theta += omega >> 12;
                theta = theta > INT64_C(0xFFFFFFFF) || theta < -INT64_C(0xFFFFFFFF) ? 0 : theta; /* position */
                int64_t th[MC_AXES] = { 0 }, w[MC_AXES] = { 0 }, cur[MC_AXES] = { 0 }, iq[MC_AXES];
                th[0] = theta;
                w[0] = omega;
                cur[0] = (int64_t)((n_rec * 40503u) & 0x3FFFFu) - 0x20000; /* i_q codes (1,1,16) */
                mc_fw_control_step(&fw, th, w, cur, iq);
            }
        }
    }
    fclose(f);
    printf("records %llu tx_bytes %llu tx_frames %llu resets %llu\n", (unsigned long long)n_rec,
           (unsigned long long)hal.tx_bytes, (unsigned long long)hal.tx_frames, (unsigned long long)hal.resets);
    return 0;
}
