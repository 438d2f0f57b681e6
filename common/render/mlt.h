/* Metropolis light transport in primary sample space over this renderer's
 * BDPT: the two mappings (PSSMLT, Kelemen et al. 2002; multiplexed MLT,
 * Hachisuka et al. 2014), the scalar target, pool samples and chains with
 * expected-value splatting (design section 1).
 *
 * A chain is owned by one thread at a time; a mf_mlt_worker is one
 * thread's scratch space and may serve any number of chains in turn. */
#ifndef MF_RENDER_MLT_H
#define MF_RENDER_MLT_H

#include "render/bdpt.h"
#include "render/pss.h"

enum mf_mlt_kind { MF_MLT_PSSMLT, MF_MLT_MMLT };

struct mf_mlt_setup {
    enum mf_mlt_kind kind;
    int max_depth, min_depth; /* chains target paths with depth in [min, max] */
    int rr_depth;             /* PSSMLT only; MMLT paths have a fixed depth */
    enum mf_mis mis;
    struct mf_pss_options pss;
    int width, height;
    uint64_t seed; /* the job seed */
    /* Tests only: every n-th proposal of a chain gets a NaN splat (0: off). */
    uint64_t inject_nonfinite;
    /* No area light in the scene: the strategies with s = 0 are exactly
     * zero. PSSMLT skips them; MMLT picks among the other depth + 1. */
    int skip_s0;
    /* The caustic pass (render/caustic.h) carries the paths it owns: the
     * chains, the pool and b* leave them out. */
    int caustic_pass;
};

struct mf_mlt_worker {
    struct mf_bdpt *bdpt;
    struct mf_splats prop;
    struct mf_path_ctx ctx;
};

int mf_mlt_worker_init(struct mf_mlt_worker *w, const struct mf_mlt_setup *setup,
                       const struct mf_scene *scene, const struct mf_bvh *bvh);
void mf_mlt_worker_close(struct mf_mlt_worker *w);

/* C*: the luminance of the summed splats, kept positive wherever any splat
 * is non-zero (max(lum, 1e-3 max |component|)). NaN if a splat is not
 * finite. */
float mf_mlt_target(const struct mf_splats *splats);

/* Evaluates the path of the current state: rewinds pss, reads the image
 * position from the first two camera coordinates, and fills out. depth is
 * the MMLT chain's depth (ignored for PSSMLT). Returns C*. */
float mf_mlt_eval(struct mf_mlt_worker *w, const struct mf_mlt_setup *setup, struct mf_pss *pss,
                  int depth, struct mf_splats *out);

/* Initializes pss to pool sample `index` (of the given depth for MMLT):
 * keyed by (job seed, depth, index) alone, with its image position taken
 * from a jittered R2 low-discrepancy sequence so that any number of pool
 * samples covers the image evenly. */
int mf_mlt_pool_state(struct mf_pss *pss, const struct mf_mlt_setup *setup, int depth,
                      uint64_t index);

/* The weight C* of pool sample `index`, using pss as scratch. */
float mf_mlt_pool_weight(struct mf_mlt_worker *w, const struct mf_mlt_setup *setup,
                         struct mf_pss *pss, int depth, uint64_t index);

struct mf_chain {
    uint64_t id;
    uint64_t pool_index;
    int depth;
    struct mf_pss pss;
    struct mf_splats cur;
    float c_cur;
    uint64_t mutations;
    uint64_t small_proposed, small_accepted, large_proposed, large_accepted;
    uint64_t nonfinite; /* proposals whose contribution was NaN or infinite */
};

/* Replays pool sample pool_index as chain `id`'s start. Returns 0 when
 * the replayed C* matches expected (relative 1e-4), 1 on a mismatch (the
 * chain must be re-seeded), or a negative code. */
int mf_chain_start(struct mf_chain *c, struct mf_mlt_worker *w, const struct mf_mlt_setup *setup,
                   uint64_t id, uint64_t pool_index, int depth, float expected);
void mf_chain_close(struct mf_chain *c);

/* Runs n mutations, adding each one's expected-value splats (proposal with
 * a / C*(v), current with (1 - a) / C*(u)) to film. Pixel values are then
 * P b* S / N_mut. Returns 0 or MF_ENOMEM. */
int mf_chain_run(struct mf_chain *c, struct mf_mlt_worker *w, const struct mf_mlt_setup *setup,
                 uint64_t n, struct mf_film *film);

/* A chain between two mutations, as one holder hands it to the next
 * (design section 7): the primary sample vectors with each coordinate's
 * "last modified" stamp, the iteration counters the lazy mutations
 * compare those stamps with, the mutation RNG and C* of the current
 * sample. The current sample's splats are not kept: replaying the
 * vectors gives them again (every coordinate the current path reads is
 * stamped with the current iteration, so the replay reads them as they
 * are and draws no random number). */
struct mf_chain_state {
    uint64_t id;
    uint64_t rng_state, rng_inc;
    uint64_t iteration, last_large;
    uint64_t mutations;
    float target;
    size_t count[MF_STREAM_COUNT];
    float *value[MF_STREAM_COUNT];
    uint64_t *modified[MF_STREAM_COUNT];
};

/* Coordinates a stream of a handed-back state may hold: far more than a
 * path of MF_ADMISSION_MAX_DEPTH bounces reads, and a bound on what a peer
 * can make either end keep. */
#define MF_CHAIN_STATE_MAX_COORDS 4096

/* Copies c's state into s, allocating its vectors (s is then the caller's
 * to close). Returns 0 or MF_ENOMEM. */
int mf_chain_save(const struct mf_chain *c, struct mf_chain_state *s);
/* A deep copy of src into dst (dst's own vectors are allocated). */
int mf_chain_state_copy(struct mf_chain_state *dst, const struct mf_chain_state *src);
/* Frees the vectors; s is left empty. */
void mf_chain_state_close(struct mf_chain_state *s);
/* Whether a state from a peer can be continued: at most
 * MF_CHAIN_STATE_MAX_COORDS per stream, every value finite in [0, 1),
 * every stamp and last_large at most iteration, C* finite and positive,
 * an odd RNG increment. Returns 0, or MF_EPROTO with the first reason in
 * why. Borrowed vectors are fine (nothing is freed). */
int mf_chain_state_check(const struct mf_chain_state *s, char *why, size_t why_len);
/* Continues chain s->id from s (checked), with its pool identity kept for
 * reports. reseed: the state was issued before, so the chain goes on with
 * fresh random numbers keyed by key; otherwise s's own RNG continues, and
 * the chain makes exactly the mutations its previous holder would have.
 * Returns 0, 1 when the replayed C* differs from s->target (relative
 * 1e-4) or is not positive (the caller starts the chain from its pool
 * sample instead), or a negative code. */
int mf_chain_resume(struct mf_chain *c, struct mf_mlt_worker *w, const struct mf_mlt_setup *setup,
                    uint64_t pool_index, int depth, const struct mf_chain_state *s, int reseed,
                    uint64_t key);

#endif
