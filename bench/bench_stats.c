/* The in-process engine's per-round statistics, alone: the batch of tile
 * sums (mf_conv_add_batch), the R-hat diagnosis of every tile
 * (mf_conv_diagnose) and the error estimate (mf_conv_error), on group
 * films of a given size that grow by a noisy round each time, as a
 * render's do. Prints each part's median and range over the rounds, in
 * milliseconds.
 *
 *   bench_stats [WIDTH HEIGHT [GROUPS [ROUNDS [THREADS]]]]   (default 1024 1024 16 12 1)
 *
 * THREADS: the error estimate's pass over the groups on that many threads
 * (mf_conv_error_threads), as the in-process engine runs it.
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "base/clock.h"
#include "base/heap.h"
#include "base/rng.h"
#include "stats/convergence.h"

static int cmp(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

static void print_part(const char *name, double *ms, int n)
{
    qsort(ms, (size_t)n, sizeof(double), cmp);
    printf("  %-10s median %8.1f ms  (%.1f-%.1f)\n", name, ms[n / 2], ms[0], ms[n - 1]);
}

int main(int argc, char **argv)
{
    int width = argc > 2 ? atoi(argv[1]) : 1024, height = argc > 2 ? atoi(argv[2]) : 1024;
    int groups = argc > 3 ? atoi(argv[3]) : 16, rounds = argc > 4 ? atoi(argv[4]) : 12;
    int threads = argc > 5 ? atoi(argv[5]) : 1;
    if (width < 16 || height < 16 || groups < 2 || groups > 256 || rounds < 5 || rounds > 64 ||
        threads < 1 || threads > 64) {
        fprintf(stderr,
                "bench_stats: WIDTH, HEIGHT >= 16, GROUPS 2..256, ROUNDS 5..64, THREADS 1..64\n");
        return 2;
    }
    mf_heap_tune(); /* as the programs do: the estimate's buffers come from the heap */
    size_t pixels = (size_t)width * (size_t)height;
    double **films = calloc((size_t)groups, sizeof(*films));
    uint64_t *mutations = calloc((size_t)groups, sizeof(*mutations));
    for (int g = 0; g < groups; g++)
        films[g] = calloc(3 * pixels, sizeof(double));
    struct mf_conv conv;
    if (mf_conv_init(&conv, groups, width, height, 16, 64) < 0)
        return 1;
    double *ms[3];
    for (int k = 0; k < 3; k++)
        ms[k] = calloc((size_t)rounds, sizeof(double));
    uint64_t state = 1;
    int kept = 0;
    for (int r = 0; r < rounds; r++) {
        /* A round: every pixel of every group gains an exponential
         * amount about its own level (a gradient across the image). */
        for (int g = 0; g < groups; g++) {
            for (size_t p = 0; p < pixels; p++) {
                double level = 0.2 + (double)(p % (size_t)width) / width;
                state = mf_rng_hash3(state, p, (uint64_t)g);
                double u = ((double)(state >> 11) + 0.5) * 0x1p-53;
                for (int c = 0; c < 3; c++)
                    films[g][3 * p + c] += level * -__builtin_log(u) * (1.0 + 0.1 * c);
            }
            mutations[g] += pixels;
        }
        const double *const *f = (const double *const *)films;
        double t0 = mf_clock_now();
        mf_conv_add_batch(&conv, f, mutations);
        double t1 = mf_clock_now();
        struct mf_conv_summary s;
        int ok = mf_conv_diagnose(&conv, &s) == 0;
        double t2 = mf_clock_now();
        double e = mf_conv_error_threads(f, mutations, groups, width, height, (double)pixels, NULL,
                                         NULL, NULL, NULL, NULL, NULL, NULL, threads);
        double t3 = mf_clock_now();
        if (!ok) /* fewer than 4 batches: no diagnosis yet */
            continue;
        ms[0][kept] = 1e3 * (t1 - t0);
        ms[1][kept] = 1e3 * (t2 - t1);
        ms[2][kept] = 1e3 * (t3 - t2);
        kept++;
        if (r == rounds - 1)
            printf("last round: max R-hat %.4f, estimated relMSE %.3g\n", s.max_rhat, e);
    }
    printf("%dx%d, %d groups, %d rounds with a diagnosis, the estimate on %d thread%s:\n", width,
           height, groups, kept, threads, threads > 1 ? "s" : "");
    print_part("batch", ms[0], kept);
    print_part("diagnosis", ms[1], kept);
    print_part("error", ms[2], kept);
    mf_conv_close(&conv);
    for (int g = 0; g < groups; g++)
        free(films[g]);
    free(films);
    free(mutations);
    for (int k = 0; k < 3; k++)
        free(ms[k]);
    return 0;
}
