/*
 * mc_dsp_runner.c -- standalone runner of the DSP blocks' check entry point
 * (mc_dsp_run, mc_dsp_check.h), so the cross-checks can run under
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
 * block: the ids of mc_dsp_check.h; words, n_in, n_out must be its shape
 * (mc_dsp_shape).  Exit status 0 ok, 1 a record was refused, 2 usage / I/O /
 * format error.
 */
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "mc_dsp_check.h"
#include "mc_params.h"

#define MARKER ((int64_t)0x0102030405060708)
#define MAX_WORDS ((int64_t)1 << 28)
#define N_COEFS ((int64_t)(sizeof(mc_dsp_coefs_t) / 8))

typedef char mc_dsp_runner_coefs_check[sizeof(mc_dsp_coefs_t) == MC_DSP_N_COEFS * sizeof(int64_t) ? 1 : -1];

static int rd(FILE *fp, int64_t *dst, int64_t count)
{
    return count == 0 || fread(dst, sizeof *dst, (size_t)count, fp) == (size_t)count;
}

static int wr(FILE *fp, const int64_t *src, int64_t count)
{
    return count == 0 || fwrite(src, sizeof *src, (size_t)count, fp) == (size_t)count;
}

static int record(FILE *in, FILE *out, int64_t r)
{
    int64_t h[8], shape[4];
    int64_t nb, ns, w, n_in, n_out, want, n_c, n_st, n_i, n_o, n_tr, status;
    int64_t *st, *iv, *ov, *tr;
    mc_dsp_coefs_t coefs;
    int rc = 2;
    if (!rd(in, h, 8)) {
        fprintf(stderr, "mc_dsp_runner: truncated header (record %lld)\n", (long long)r);
        return 2;
    }
    nb = h[1]; ns = h[2]; w = h[3]; n_in = h[4]; n_out = h[5]; want = h[6]; n_c = h[7];
    if (h[0] < 0 || h[0] >= MC_DSP_N_BLOCKS || mc_dsp_shape((int32_t)h[0], shape) != 0 || nb < 0 || ns < 0 ||
        nb > MAX_WORDS || ns > MAX_WORDS || nb * ns > MAX_WORDS || w != shape[0] || n_in != shape[1] ||
        n_out != shape[2] || (want != 0 && want != 1) || (n_c != 0 && (n_c != N_COEFS || !shape[3]))) {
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
    status = mc_dsp_run((int32_t)h[0], st, n_c != 0 ? &coefs : NULL, nb, ns, iv, n_out ? ov : NULL,
                        want ? tr : NULL);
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
