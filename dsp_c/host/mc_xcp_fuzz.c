/*
 * mc_xcp_fuzz.c -- random and mutated XCP command packets into mc_xcp_command (host-only; built
 * with UBSan + ASan by tests/test_calibration.py): nothing may crash or read outside the window
 * and the identification (ID_SIZE bytes at ID_ADDR, just past the window), every answer fits a
 * CTO, every positive UPLOAD / SHORT_UPLOAD answer holds the window's or the identification's
 * bytes, every positive GET_ID names the identification (MTA at ID_ADDR, length ID_SIZE);
 * DOWNLOAD into the calibration range [WR_OFF, WR_OFF + WR_SIZE): the write callback is called
 * only with whole aligned words inside the range (it applies them to the window, refusing a
 * write whose first byte is 0xEE); a positive DOWNLOAD moves the MTA past its bytes, a refused
 * one leaves it.
 *
 *     mc_xcp_fuzz N SEED     prints "packets N answered A positive P errors E uploads U writes W
 *                            ids I id_uploads J"
 */
#include <stdio.h>
#include <stdlib.h>

#include "mc_xcp.h"

#define MC_XCP_ERR_GENERIC_FUZZ 0x31u

#define WINDOW 300u
#define BASE 0x9000u
#define WR_OFF 40u
#define WR_SIZE 64u
#define ID_ADDR (BASE + WINDOW + 24u)
#define ID_SIZE 33u

static uint32_t rng_state;

static unsigned long writes, bad_calls, ids, id_uploads;

static uint32_t fuzz_write(void *ctx, uint32_t off, const unsigned char *bytes, uint32_t n)
{
    unsigned char *mem = (unsigned char *)ctx;
    uint32_t i;
    if (n == 0u || n % MC_XCP_WORD != 0u || off < WR_OFF || (off - WR_OFF) % MC_XCP_WORD != 0u ||
        off - WR_OFF > WR_SIZE || n > WR_SIZE - (off - WR_OFF)) {
        bad_calls++;
        return MC_XCP_ERR_GENERIC_FUZZ;
    }
    if (bytes[0] == 0xEEu) {
        return MC_XCP_ERR_OUT_OF_RANGE;
    }
    for (i = 0; i < n; i++) {
        mem[off + i] = bytes[i];
    }
    writes++;
    return 0;
}

static uint32_t rnd(void)
{
    rng_state ^= rng_state << 13;
    rng_state ^= rng_state >> 17;
    rng_state ^= rng_state << 5;
    return rng_state;
}

int main(int argc, char **argv)
{
    /* exactly WINDOW bytes on the heap: ASan reports any read past them */
    unsigned char *mem = (unsigned char *)malloc(WINDOW);
    char *id = (char *)malloc(ID_SIZE); /* the same for the identification */
    static const mc_proto_byte_t valid[][8] = {
        { MC_XCP_CMD_CONNECT, 0 },
        { MC_XCP_CMD_GET_STATUS },
        { MC_XCP_CMD_SET_MTA, 0, 0, 0, 0x00, 0x90, 0, 0 },
        { MC_XCP_CMD_UPLOAD, 7 },
        { MC_XCP_CMD_SHORT_UPLOAD, 4, 0, 0, 0x28, 0x91, 0, 0 },
        { MC_XCP_CMD_SYNCH },
        { MC_XCP_CMD_GET_COMM_MODE_INFO },
        { MC_XCP_CMD_DISCONNECT },
        { MC_XCP_CMD_SET_MTA, 0, 0, 0, 0x28, 0x90, 0, 0 },
        { MC_XCP_CMD_DOWNLOAD, 6, 1, 2, 3, 4, 5, 6 },
        { MC_XCP_CMD_DOWNLOAD, 2, 7, 8 },
        { MC_XCP_CMD_DOWNLOAD, 6, 0xEE, 2, 3, 4, 5, 6 },
        { MC_XCP_CMD_GET_ID, MC_XCP_ID_ASCII },
        { MC_XCP_CMD_GET_ID, MC_XCP_ID_EPK },
        { MC_XCP_CMD_SHORT_UPLOAD, 7, 0, 0, 0x3C, 0x91, 0, 0 },
        { MC_XCP_CMD_UPLOAD, 3 },
    };
    mc_xcp_t x;
    mc_proto_byte_t cto[8], res[MC_XCP_MAX_CTO];
    unsigned long n_total, k, answered = 0, positive = 0, errors = 0, uploads = 0;
    uint32_t i, script = 0, mta0;
    if (argc != 3 || mem == NULL || id == NULL) {
        fprintf(stderr, "usage: mc_xcp_fuzz N SEED\n");
        return 2;
    }
    n_total = strtoul(argv[1], NULL, 10);
    rng_state = (uint32_t)strtoul(argv[2], NULL, 10) | 1u;
    for (i = 0; i < WINDOW; i++) {
        mem[i] = (unsigned char)((i * 37u + 11u) & 0xFFu);
    }
    for (i = 0; i < ID_SIZE; i++) {
        id[i] = (char)('A' + (char)(i % 26u));
    }
    mc_xcp_init(&x, mem, WINDOW, BASE);
    mc_xcp_calibration(&x, WR_OFF, WR_SIZE, fuzz_write, mem);
    mc_xcp_identification(&x, id, ID_SIZE, ID_ADDR);
    for (k = 0; k < n_total; k++) {
        uint32_t n, r, kind = script > 0u ? 4u : rnd() % 5u;
        if (kind == 4u) { /* a calibration write: SET_MTA near the range (mostly on a word), 6 + 2 bytes */
            if (script == 0u) {
                uint32_t a = BASE + WR_OFF - 16u + rnd() % (WR_SIZE + 32u);
                if (rnd() % 4u != 0u) {
                    a -= (a - BASE) % MC_XCP_WORD;
                }
                cto[0] = MC_XCP_CMD_SET_MTA;
                cto[1] = cto[2] = cto[3] = 0;
                mc_proto_put_u32(cto + 4, a);
                n = 8u;
                script = 2u;
            } else {
                n = script == 2u ? 6u : 2u;
                cto[0] = MC_XCP_CMD_DOWNLOAD;
                cto[1] = (mc_proto_byte_t)n;
                for (i = 0; i < n; i++) {
                    cto[2u + i] = (mc_proto_byte_t)(rnd() & 0xFFu);
                }
                if (rnd() % 8u == 0u) {
                    cto[2] = 0xEEu; /* refused by the callback */
                }
                n += 2u;
                script--;
            }
        } else if (kind == 0u) { /* random bytes */
            n = rnd() % 9u;
            for (i = 0; i < n; i++) {
                cto[i] = (mc_proto_byte_t)(rnd() & 0xFFu);
            }
        } else { /* a valid command, cut short or with bytes flipped, addresses near the window */
            const mc_proto_byte_t *v = valid[rnd() % (sizeof valid / sizeof valid[0])];
            n = 1u + rnd() % 8u;
            for (i = 0; i < 8u; i++) {
                cto[i] = v[i];
            }
            if (kind == 2u) {
                uint32_t a = BASE - 16u + rnd() % (WINDOW + 24u + ID_SIZE + 32u);
                cto[1] = (mc_proto_byte_t)(rnd() % 10u);
                cto[4] = (mc_proto_byte_t)(a & 0xFFu);
                cto[5] = (mc_proto_byte_t)((a >> 8) & 0xFFu);
            } else if (kind == 3u) {
                cto[rnd() % 8u] = (mc_proto_byte_t)(rnd() & 0xFFu);
            }
        }
        mta0 = x.mta;
        r = mc_xcp_command(&x, cto, n, res);
        if (r > 0u && n >= 2u && cto[0] == MC_XCP_CMD_DOWNLOAD &&
            x.mta != (res[0] == MC_XCP_PID_RES ? mta0 + cto[1] : mta0)) {
            fprintf(stderr, "packet %lu: DOWNLOAD moved the MTA wrongly\n", k);
            return 1;
        }
        if (r > MC_XCP_MAX_CTO) {
            fprintf(stderr, "packet %lu: answer of %u bytes\n", k, r);
            return 1;
        }
        if (r == 0u) {
            continue;
        }
        answered++;
        if (res[0] == MC_XCP_PID_RES) {
            positive++;
            if (n > 0u && (cto[0] == MC_XCP_CMD_SHORT_UPLOAD || cto[0] == MC_XCP_CMD_UPLOAD)) {
                uint32_t a = x.mta - cto[1]; /* the MTA moved past the bytes read */
                int in_id = a >= ID_ADDR;
                uploads++;
                id_uploads += in_id ? 1u : 0u;
                for (i = 0; i < cto[1]; i++) {
                    if (res[1u + i] != (in_id ? (mc_proto_byte_t)id[a - ID_ADDR + i] : mem[a - BASE + i])) {
                        fprintf(stderr, "packet %lu: upload byte %u differs from the memory\n", k, i);
                        return 1;
                    }
                }
            }
            if (n > 0u && cto[0] == MC_XCP_CMD_GET_ID) {
                ids++;
                if (r != 8u || res[1] != 0u || mc_proto_get_u32(res + 4) != ID_SIZE || x.mta != ID_ADDR) {
                    fprintf(stderr, "packet %lu: GET_ID does not name the identification\n", k);
                    return 1;
                }
            }
        } else if (res[0] == MC_XCP_PID_ERR && r == 2u) {
            errors++;
        } else {
            fprintf(stderr, "packet %lu: answer PID 0x%02X\n", k, (unsigned)res[0]);
            return 1;
        }
    }
    if (bad_calls != 0u) {
        fprintf(stderr, "%lu write callbacks outside whole words of the range\n", bad_calls);
        return 1;
    }
    printf("packets %lu answered %lu positive %lu errors %lu uploads %lu writes %lu ids %lu id_uploads %lu\n",
           n_total, answered, positive, errors, uploads, writes, ids, id_uploads);
    free(mem);
    free(id);
    return 0;
}
