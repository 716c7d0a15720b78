/*
 * mc_dsp_runner.c -- standalone runner of the DSP blocks' check entry points
 * (mc_<block>_run), so the cross-checks can run under
 * -fsanitize=undefined,address without loading ASan into Python.  Host-only
 * code (stdio, malloc).
 *
 *     mc_dsp_runner IN.bin OUT.bin
 *
 * IN:  "MCDSPIN2", marker 0x0102030405060708, n_records, then per record:
 *      block, n_batch, n_steps, words, n_in, n_out, want_trace, n_coefs,
 *      coefs[n_coefs], state[n_batch*words], in[n_in*n_steps*n_batch]
 *      (n_coefs: 0 = the spec's set, or MC_DSP_N_COEFS = an mc_dsp_coefs_t in field order,
 *      for the blocks that take one: mc_eso .. mc_pos_pi)
 * OUT: "MCDSPRS1", marker, n_records, then per record:
 *      status, out[n_out*n_steps*n_batch], trace[n_steps*n_batch*words] (if
 *      want_trace), state[n_batch*words] (final)
 * Blocks: 0 mc_power (words 0), 1 mc_ma_deriv, 2 mc_eso, 3 mc_rcsmc,
 * 4 mc_csmc, 5 mc_vel_pi, 6 mc_pos_pi.  Exit status 0 ok, 1 a record was
 * refused, 2 usage / I/O / format error.
 */
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "mc_csmc.h"
#include "mc_eso.h"
#include "mc_ma_deriv.h"
#include "mc_pos_pi.h"
#include "mc_power.h"
#include "mc_rcsmc.h"
#include "mc_vel_pi.h"

#define MARKER ((int64_t)0x0102030405060708)
#define MAX_WORDS ((int64_t)1 << 28)
#define N_COEFS ((int64_t)(sizeof(mc_dsp_coefs_t) / 8))

static const struct {
    int64_t words, n_in, n_out, coefs; /* coefs: 1 when the block takes an mc_dsp_coefs_t */
} BLOCK_SHAPE[7] = {
    {0, 1, 1, 0},
    {(int64_t)(sizeof(mc_ma_deriv_t) / 8), 1, 1, 0},
    {(int64_t)(sizeof(mc_eso_t) / 8), 2, 0, 1},
    {(int64_t)(sizeof(mc_rcsmc_t) / 8), 3, 2, 1},
    {(int64_t)(sizeof(mc_csmc_t) / 8), 2, 2, 1},
    {(int64_t)(sizeof(mc_vel_pi_t) / 8), 2, 2, 1},
    {(int64_t)(sizeof(mc_pos_pi_t) / 8), 2, 2, 1},
};
typedef char mc_dsp_runner_coefs_check[sizeof(mc_dsp_coefs_t) == MC_DSP_N_COEFS * sizeof(int64_t) ? 1 : -1];

static int rd(FILE *fp, int64_t *dst, int64_t count)
{
    return count == 0 || fread(dst, sizeof *dst, (size_t)count, fp) == (size_t)count;
}

static int wr(FILE *fp, const int64_t *src, int64_t count)
{
    return count == 0 || fwrite(src, sizeof *src, (size_t)count, fp) == (size_t)count;
}

static int32_t dispatch(int64_t block, const mc_dsp_coefs_t *c, int64_t *st, int64_t nb, int64_t ns,
                        const int64_t *in, int64_t *out, int64_t *tr)
{
    switch (block) {
    case 0: return mc_power_run(nb * ns, in, out);
    case 1: return mc_ma_deriv_run((mc_ma_deriv_t *)(void *)st, nb, ns, in, out, (mc_ma_deriv_t *)(void *)tr);
    case 2: return mc_eso_run((mc_eso_t *)(void *)st, c, nb, ns, in, out, (mc_eso_t *)(void *)tr);
    case 3: return mc_rcsmc_run((mc_rcsmc_t *)(void *)st, c, nb, ns, in, out, (mc_rcsmc_t *)(void *)tr);
    case 4: return mc_csmc_run((mc_csmc_t *)(void *)st, c, nb, ns, in, out, (mc_csmc_t *)(void *)tr);
    case 5: return mc_vel_pi_run((mc_vel_pi_t *)(void *)st, c, nb, ns, in, out, (mc_vel_pi_t *)(void *)tr);
    case 6: return mc_pos_pi_run((mc_pos_pi_t *)(void *)st, c, nb, ns, in, out, (mc_pos_pi_t *)(void *)tr);
    default: return -1;
    }
}

static int record(FILE *in, FILE *out, int64_t r)
{
    int64_t h[8];
    int64_t nb, ns, w, n_in, n_out, want, n_c, n_st, n_i, n_o, n_tr, status;
    int64_t *st, *iv, *ov, *tr;
    mc_dsp_coefs_t coefs;
    int rc = 2;
    if (!rd(in, h, 8)) {
        fprintf(stderr, "mc_dsp_runner: truncated header (record %lld)\n", (long long)r);
        return 2;
    }
    nb = h[1]; ns = h[2]; w = h[3]; n_in = h[4]; n_out = h[5]; want = h[6]; n_c = h[7];
    if (h[0] < 0 || h[0] > 6 || nb < 0 || ns < 0 || nb > MAX_WORDS || ns > MAX_WORDS || nb * ns > MAX_WORDS ||
        w != BLOCK_SHAPE[h[0]].words || n_in != BLOCK_SHAPE[h[0]].n_in || n_out != BLOCK_SHAPE[h[0]].n_out ||
        (want != 0 && want != 1) || (n_c != 0 && (n_c != N_COEFS || !BLOCK_SHAPE[h[0]].coefs))) {
        fprintf(stderr, "mc_dsp_runner: bad record header (record %lld)\n", (long long)r);
        return 2;
    }
    if (n_c != 0 && !rd(in, (int64_t *)(void *)&coefs, n_c)) {
        fprintf(stderr, "mc_dsp_runner: truncated coefficients (record %lld)\n", (long long)r);
        return 2;
    }
    n_st = nb * w; n_i = n_in * nb * ns; n_o = n_out * nb * ns; n_tr = want ? ns * nb * w : 0;
    st = calloc((size_t)n_st + 1u, sizeof *st);
    iv = calloc((size_t)n_i + 1u, sizeof *iv);
    ov = calloc((size_t)n_o + 1u, sizeof *ov);
    tr = calloc((size_t)n_tr + 1u, sizeof *tr);
    if (st == NULL || iv == NULL || ov == NULL || tr == NULL) {
        fprintf(stderr, "mc_dsp_runner: out of memory (record %lld)\n", (long long)r);
        goto done;
    }
    if (!rd(in, st, n_st) || !rd(in, iv, n_i)) {
        fprintf(stderr, "mc_dsp_runner: truncated record %lld\n", (long long)r);
        goto done;
    }
    status = dispatch(h[0], n_c != 0 ? &coefs : NULL, st, nb, ns, iv, n_out ? ov : NULL, want ? tr : NULL);
    if (!wr(out, &status, 1) || !wr(out, ov, n_o) || !wr(out, tr, n_tr) || !wr(out, st, n_st)) {
        fprintf(stderr, "mc_dsp_runner: write error\n");
        goto done;
    }
    rc = status == 0 ? 0 : 1;
done:
    free(st);
    free(iv);
    free(ov);
    free(tr);
    return rc;
}

int main(int argc, char **argv)
{
    FILE *in, *out;
    char magic[8];
    int64_t head[2], r;
    int rc = 0, worst = 0;
    if (argc != 3) {
        fprintf(stderr, "usage: mc_dsp_runner IN.bin OUT.bin\n");
        return 2;
    }
    in = fopen(argv[1], "rb");
    if (in == NULL) {
        perror(argv[1]);
        return 2;
    }
    out = fopen(argv[2], "wb");
    if (out == NULL) {
        perror(argv[2]);
        fclose(in);
        return 2;
    }
    if (fread(magic, 1, 8, in) != 8 || memcmp(magic, "MCDSPIN2", 8) != 0 || !rd(in, head, 2) ||
        head[0] != MARKER || head[1] < 0) {
        fprintf(stderr, "mc_dsp_runner: %s is not a runner input file\n", argv[1]);
        fclose(in);
        fclose(out);
        return 2;
    }
    if (fwrite("MCDSPRS1", 1, 8, out) != 8 || !wr(out, head, 2)) {
        fclose(in);
        fclose(out);
        return 2;
    }
    for (r = 0; r < head[1]; r++) {
        rc = record(in, out, r);
        if (rc > worst) {
            worst = rc;
        }
        if (rc == 2) {
            break;
        }
    }
    fclose(in);
    if (fclose(out) != 0) {
        return 2;
    }
    return worst;
}
