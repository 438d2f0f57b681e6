/* The primary sample space state of one Metropolis chain: three lazily
 * extended vectors of coordinates in [0, 1), one per sampler stream.
 *
 * Mutations are lazy (Kelemen et al. 2002, as in pbrt's MLT sampler): a
 * coordinate is perturbed only when the path reads it, using its
 * "last modified" stamp, and only the coordinates read in an iteration are
 * backed up; a rejection restores those stamped with the iteration, among
 * the ones the iteration's evaluations reached, without copying the state.
 *
 * Not thread-safe; a chain belongs to one thread at a time. */
#ifndef MF_RENDER_PSS_H
#define MF_RENDER_PSS_H

#include <stddef.h>
#include <stdint.h>

#include "render/sampler.h"

enum mf_pss_kernel {
    MF_PSS_KELEMEN,  /* exponential, between s1 and s2 (default 1/1024, 1/64) */
    MF_PSS_GAUSSIAN, /* wrapped Gaussian of the given sigma (default 0.01) */
};

struct mf_pss_options {
    float p_large;
    enum mf_pss_kernel kernel;
    float s1, s2; /* Kelemen */
    float sigma;  /* Gaussian */
};

enum { MF_PSS_KELEMEN_SIZES = 1024 };

struct mf_pss_coord {
    float value, backup;
    uint64_t modified, backup_modified;
};

struct mf_pss_stream {
    struct mf_pss_coord *x;
    size_t size, cap;
    size_t next; /* the next index the path will read */
    size_t high; /* this iteration's earlier evaluations read up to here */
};

struct mf_pss {
    struct mf_sampler base; /* first: a struct mf_pss is a struct mf_sampler */
    struct mf_pss_options opt;
    float step_scale; /* log2(s2 / s1) / 2^24, the Kelemen kernel's, computed once */
    int fast_kelemen; /* s1 <= s2, both in (0, 1), ratio below 2^100: see kelemen_step */
    /* With the default s2 / s1 = 16 (at any step scale): the step sizes
     * over s2, MF_PSS_KELEMEN_SIZES of them (pss.c, kelemen_sizes); NULL
     * for other ratios, which compute the size. */
    const float *kelemen_sizes;
    struct mf_pss_stream s[MF_STREAM_COUNT];
    struct mf_rng rng;
    /* last_large: the last accepted large step's iteration, kept with the
     * chain's state (read_coord's rule needs only the stamps). */
    uint64_t iteration, last_large;
    int large;
    int oom; /* an allocation failed: the current path is invalid */
};

void mf_pss_options_init(struct mf_pss_options *opt);
/* The range of a step scale users may ask for: far enough either way for
 * any scene (docs/BENCHMARKS.md, "Small-step size"), and never so small
 * that the float step sizes underflow to 0. */
#define MF_PSS_STEP_SCALE_MIN (1.0 / 64.0)
#define MF_PSS_STEP_SCALE_MAX 32.0
#define MF_PSS_STEP_SCALE_RANGE "from 1/64 to 32"
/* Small steps k times the defaults' size (s1, s2 and sigma; the kernel
 * and p_large are kept). */
void mf_pss_scale_steps(struct mf_pss_options *opt, float k);

/* A fresh state whose coordinates are drawn from the RNG keyed by key, in
 * the order the path reads them: evaluating a path right after init
 * replays the independent sample keyed the same way. */
void mf_pss_init(struct mf_pss *pss, const struct mf_pss_options *opt, uint64_t key);
void mf_pss_close(struct mf_pss *pss);

/* Fixes coordinate idx of a stream before the first evaluation (used for
 * the stratified image position of pool samples). Returns 0 or MF_ENOMEM. */
int mf_pss_preset(struct mf_pss *pss, enum mf_stream stream, size_t idx, float value);

/* Sets stream's coordinates to value[0..n-1], each stamped as modified
 * in iteration modified[i], replacing what the stream held (a chain
 * handed over between holders, mlt.h). Returns 0 or MF_ENOMEM. */
int mf_pss_load_stream(struct mf_pss *pss, enum mf_stream stream, const float *value,
                       const uint64_t *modified, size_t n);

/* Reseeds the mutation RNG, e.g. with the chain's own key after the start
 * state was replayed from its pool sample's key. */
void mf_pss_reseed(struct mf_pss *pss, uint64_t key);

/* Rewinds every stream to its first coordinate; call before evaluating. */
void mf_pss_rewind(struct mf_pss *pss);

/* Starts a mutation: decides large or small step. Returns 1 for large. */
int mf_pss_start_iteration(struct mf_pss *pss);
void mf_pss_accept(struct mf_pss *pss);
void mf_pss_reject(struct mf_pss *pss);

#endif
