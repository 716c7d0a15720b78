/*
 * mc_fix_runner.c -- standalone vector runner for the mc_fix cross-checks.
 *
 *     mc_fix_runner IN.bin OUT.bin
 *
 * Reads the vector sets that firmware_model.cbuild.write_vector_file wrote,
 * runs each through mc_fix_vec_run (the same entry point the shared library
 * exports to Python) and writes the results for Python to compare.  It exists
 * so that the check can run under -fsanitize=undefined,address without
 * loading ASan into the Python process.  Host-only code (stdio, malloc).
 *
 * All values are int64 in the host's byte order (the endianness marker in
 * both headers catches a mismatch).
 *
 * IN:   "MCFXVEC1", marker 0x0102030405060708, n_records, then per record:
 *       op, rnd, ovf, n_vec, n_groups,
 *       n_groups x (count, a_s, a_i, a_f, b_s, b_i, b_f, r_s, r_i, r_f, n),
 *       a[n_vec], b[n_vec]
 * OUT:  "MCFXRES1", marker, n_records, then per record:
 *       status (mc_fix_vec_run's return value), n_vec, out[n_vec]
 *       (out is all zeros unless status == 0)
 *
 * Exit status: 0 all records ran, 1 some record was refused by
 * mc_fix_vec_run, 2 usage / I/O / file format error.  Prints nothing on
 * success.
 */
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "mc_fix.h"

/* defined in mc_fix_vec.c */
int32_t mc_fix_vec_run(int32_t op, mc_fix_rnd_t rnd, mc_fix_ovf_t ovf, int64_t n_vec,
                       const int64_t *a, const int64_t *b, const int64_t *n,
                       const int64_t *a_fmt, const int64_t *b_fmt, const int64_t *r_fmt,
                       int64_t *out);

#define RUNNER_MARKER ((int64_t)0x0102030405060708)
#define RUNNER_MAX_VEC ((int64_t)1 << 30)
#define RUNNER_GROUP_WORDS 11

static int read_i64(FILE *fp, int64_t *dst, size_t count)
{
    return fread(dst, sizeof *dst, count, fp) == count;
}

static int write_i64(FILE *fp, const int64_t *src, size_t count)
{
    return fwrite(src, sizeof *src, count, fp) == count;
}

static int fail(const char *what, int64_t record)
{
    fprintf(stderr, "mc_fix_runner: %s (record %lld)\n", what, (long long)record);
    return 2;
}

/* One record: read it, run it, write its results.  Returns 0 ok, 1 refused,
 * 2 error. */
static int run_record(FILE *in, FILE *out, int64_t record)
{
    int64_t head[5];
    int64_t g[RUNNER_GROUP_WORDS];
    int64_t n_vec, n_groups, k, pos = 0;
    int64_t *buf = NULL;
    int64_t *a, *b, *n, *af, *bf, *rf, *res;
    int64_t status64;
    int32_t status;
    int rc = 2;

    if (!read_i64(in, head, 5)) {
        return fail("truncated record header", record);
    }
    n_vec = head[3];
    n_groups = head[4];
    if (n_vec < 0 || n_vec > RUNNER_MAX_VEC || n_groups < 0 || n_groups > n_vec ||
        head[0] < 0 || head[0] > 255 || head[1] < 0 || head[1] > 255 || head[2] < 0 || head[2] > 255) {
        return fail("bad record header", record);
    }
    /* a, b, n, 3 x 3 format columns, out: 13 words a vector */
    buf = (int64_t *)calloc((size_t)(n_vec > 0 ? n_vec : 1) * 13u, sizeof *buf);
    if (buf == NULL) {
        return fail("out of memory", record);
    }
    a = buf;
    b = a + n_vec;
    n = b + n_vec;
    af = n + n_vec;
    bf = af + 3 * n_vec;
    rf = bf + 3 * n_vec;
    res = rf + 3 * n_vec;

    for (k = 0; k < n_groups; ++k) {
        int64_t j, count;
        if (!read_i64(in, g, RUNNER_GROUP_WORDS)) {
            fail("truncated group table", record);
            goto done;
        }
        count = g[0];
        if (count < 0 || count > n_vec - pos) {
            fail("group counts exceed n_vec", record);
            goto done;
        }
        for (j = pos; j < pos + count; ++j) {
            memcpy(af + 3 * j, g + 1, 3 * sizeof *g);
            memcpy(bf + 3 * j, g + 4, 3 * sizeof *g);
            memcpy(rf + 3 * j, g + 7, 3 * sizeof *g);
            n[j] = g[10];
        }
        pos += count;
    }
    if (pos != n_vec) {
        fail("group counts do not add up to n_vec", record);
        goto done;
    }
    if (!read_i64(in, a, (size_t)n_vec) || !read_i64(in, b, (size_t)n_vec)) {
        fail("truncated codes", record);
        goto done;
    }

    status = mc_fix_vec_run((int32_t)head[0], (mc_fix_rnd_t)head[1], (mc_fix_ovf_t)head[2], n_vec,
                            a, b, n, af, bf, rf, res);
    if (status != 0) {
        memset(res, 0, (size_t)n_vec * sizeof *res);
    }
    status64 = status;
    if (!write_i64(out, &status64, 1) || !write_i64(out, &n_vec, 1) ||
        !write_i64(out, res, (size_t)n_vec)) {
        fail("cannot write results", record);
        goto done;
    }
    rc = status == 0 ? 0 : 1;
done:
    free(buf);
    return rc;
}

int main(int argc, char **argv)
{
    static const char magic_in[8] = {'M', 'C', 'F', 'X', 'V', 'E', 'C', '1'};
    static const char magic_out[8] = {'M', 'C', 'F', 'X', 'R', 'E', 'S', '1'};
    char magic[8];
    int64_t marker, n_records, r;
    int64_t out_head[2];
    FILE *in, *out;
    int rc = 0;

    if (argc != 3) {
        fprintf(stderr, "usage: %s IN.bin OUT.bin\n", argc > 0 ? argv[0] : "mc_fix_runner");
        return 2;
    }
    in = fopen(argv[1], "rb");
    if (in == NULL) {
        fprintf(stderr, "mc_fix_runner: cannot open %s\n", argv[1]);
        return 2;
    }
    if (fread(magic, 1, sizeof magic, in) != sizeof magic || memcmp(magic, magic_in, sizeof magic) != 0 ||
        !read_i64(in, &marker, 1) || marker != RUNNER_MARKER || !read_i64(in, &n_records, 1) ||
        n_records < 0) {
        fprintf(stderr, "mc_fix_runner: %s is not a vector file of this host's byte order\n", argv[1]);
        fclose(in);
        return 2;
    }
    out = fopen(argv[2], "wb");
    if (out == NULL) {
        fprintf(stderr, "mc_fix_runner: cannot create %s\n", argv[2]);
        fclose(in);
        return 2;
    }
    out_head[0] = RUNNER_MARKER;
    out_head[1] = n_records;
    if (fwrite(magic_out, 1, sizeof magic_out, out) != sizeof magic_out || !write_i64(out, out_head, 2)) {
        rc = fail("cannot write results", -1);
    }
    for (r = 0; r < n_records && rc != 2; ++r) {
        int one = run_record(in, out, r);
        if (one > rc) {
            rc = one;
        }
    }
    fclose(in);
    if (fclose(out) != 0 && rc != 2) {
        rc = fail("cannot write results", -1);
    }
    return rc;
}
