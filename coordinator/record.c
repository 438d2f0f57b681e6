/* A job's records on disk (record.h): the byte buffer and reader they use,
 * the atomic write, and job.rec and prep.rec. */
#include "record.h"

#include <errno.h>
#include <fcntl.h>
#include <stddef.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "base/array.h"
#include "base/error.h"
#include "base/log.h"
#include "base/path.h"
#include "coord_int.h"

#define JOB_MAGIC 0x314f4a464dULL  /* "MFJO1" */
#define PREP_MAGIC 0x335250464dULL /* "MFPR3": the pass's variance, the pool's per-pixel errors */
/* The layout before it ("MFPR2"): loads, the variance and the per-pixel
 * errors unknown. */
#define PREP_MAGIC_NO_VAR 0x325250464dULL
/* The caustic pass's result up to its timing and the plan's estimates,
 * which only the report of the run that made them needs: the record's
 * layout stays as it was, and a restart reports the pass without them. */
#define CAUSTIC_RECORD_BYTES offsetof(struct mf_caustic_result, round_seconds)

void record_put(struct record_buf *b, const void *data, size_t n)
{
    if (b->failed || n == 0)
        return;
    if (mf_array_reserve((void **)&b->data, &b->cap, b->len + n, 1) < 0) {
        b->failed = 1;
        return;
    }
    memcpy(b->data + b->len, data, n);
    b->len += n;
}

void record_put_u64(struct record_buf *b, uint64_t v)
{
    record_put(b, &v, sizeof(v));
}

void record_put_str(struct record_buf *b, const char *s)
{
    size_t n = s ? strlen(s) : 0;
    record_put_u64(b, n);
    record_put(b, s, n);
}

void record_buf_free(struct record_buf *b)
{
    free(b->data);
    memset(b, 0, sizeof(*b));
}

void record_get(struct record_in *r, void *out, size_t n)
{
    if (!r->failed && fread(out, 1, n, r->f) != n)
        r->failed = 1;
    if (r->failed)
        memset(out, 0, n);
}

uint64_t record_get_u64(struct record_in *r)
{
    uint64_t v;
    record_get(r, &v, sizeof(v));
    return v;
}

void record_get_str(struct record_in *r, char *out, size_t n)
{
    uint64_t len = record_get_u64(r);
    if (len >= n) {
        r->failed = 1;
        len = 0;
    }
    record_get(r, out, (size_t)len);
    out[r->failed ? 0 : len] = '\0';
}

void record_expect(struct record_in *r, uint64_t want)
{
    if (record_get_u64(r) != want)
        r->failed = 1;
}

static int write_all(int fd, const void *data, size_t n)
{
    const uint8_t *p = data;
    while (n > 0) {
        ssize_t k = write(fd, p, n);
        if (k < 0 && errno == EINTR)
            continue;
        if (k <= 0)
            return -1;
        p += k;
        n -= (size_t)k;
    }
    return 0;
}

int record_write_atomic(const char *path, const struct record_part *parts, size_t n)
{
    char tmp[4300], dir[4300];
    snprintf(tmp, sizeof(tmp), "%s.tmp", path);
    int fd = open(tmp, O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
    if (fd < 0)
        return MF_EIO;
    int bad = 0;
    for (size_t i = 0; !bad && i < n; i++)
        bad = write_all(fd, parts[i].data, parts[i].len) < 0;
    bad |= fsync(fd) != 0;
    bad |= close(fd) != 0;
    if (bad || rename(tmp, path) != 0) {
        unlink(tmp);
        return MF_EIO;
    }
    /* The rename itself is durable once the folder is. */
    mf_path_dirname(path, dir, sizeof(dir));
    int dfd = open(dir, O_RDONLY | O_DIRECTORY | O_CLOEXEC);
    if (dfd >= 0) {
        bad = fsync(dfd) != 0;
        close(dfd);
    }
    return bad ? MF_EIO : 0;
}

static void path_of(const struct job *j, const char *name, char *out, size_t n)
{
    snprintf(out, n, "%s/%s", j->dir, name);
}

static int save(const struct job *j, const char *name, struct record_buf *b)
{
    char path[4300];
    path_of(j, name, path, sizeof(path));
    struct record_part part = {b->data, b->len};
    int rc = b->failed ? MF_ENOMEM : record_write_atomic(path, &part, 1);
    record_buf_free(b);
    if (rc < 0)
        mf_log_warn("coordinator: job %s: cannot write %s: %s", j->id, name, mf_strerror(rc));
    return rc;
}

/* Opens a record whose magic is magic or, when older is not 0, older;
 * returns 1 for older, 0 for magic, or a negative code. */
static int open_in_either(const struct job *j, const char *name, struct record_in *r,
                          uint64_t magic, uint64_t older, char *why, size_t why_len)
{
    char path[4300];
    path_of(j, name, path, sizeof(path));
    r->failed = 0;
    r->f = fopen(path, "rb");
    if (r->f == NULL) {
        snprintf(why, why_len, "%s is missing", name);
        return MF_EIO;
    }
    uint64_t got = record_get_u64(r);
    if (older != 0 && got == older)
        return 1;
    if (got != magic) {
        snprintf(why, why_len, "%s is not a record of this coordinator's layout", name);
        fclose(r->f);
        return MF_EINVAL;
    }
    return 0;
}

static int open_in(const struct job *j, const char *name, struct record_in *r, uint64_t magic,
                   char *why, size_t why_len)
{
    return open_in_either(j, name, r, magic, 0, why, why_len);
}

static int close_in(struct record_in *r, const char *name, char *why, size_t why_len)
{
    fclose(r->f);
    if (r->failed) {
        snprintf(why, why_len, "%s is truncated or of another layout", name);
        return MF_EINVAL;
    }
    return 0;
}

int record_job_save(const struct job *j)
{
    struct record_buf b = {0};
    struct mf_engine_options o = j->opt;
    o.reference = NULL;
    o.on_round = NULL;
    o.user = NULL;
    o.pool.cancel = NULL;
    record_put_u64(&b, JOB_MAGIC);
    record_put_u64(&b, sizeof(o));
    record_put(&b, &o, sizeof(o));
    record_put_u64(&b, j->want_width);
    record_put_u64(&b, j->want_height);
    record_put_str(&b, j->name);
    record_put_str(&b, j->scene_rel);
    record_put_u64(&b, j->file_count);
    for (size_t i = 0; i < j->file_count; i++) {
        record_put_str(&b, j->file_path[i]);
        record_put(&b, j->file_sha[i], MF_SHA256_BYTES);
        record_put_u64(&b, j->file_size[i]);
    }
    return save(j, "job.rec", &b);
}

int record_job_load(struct job *j, char *why, size_t why_len)
{
    struct record_in r;
    int rc = open_in(j, "job.rec", &r, JOB_MAGIC, why, why_len);
    if (rc < 0)
        return rc;
    record_expect(&r, sizeof(j->opt));
    record_get(&r, &j->opt, sizeof(j->opt));
    j->want_width = (unsigned)record_get_u64(&r);
    j->want_height = (unsigned)record_get_u64(&r);
    record_get_str(&r, j->name, sizeof(j->name));
    record_get_str(&r, j->scene_rel, sizeof(j->scene_rel));
    uint64_t n = record_get_u64(&r);
    if (n > 4096)
        r.failed = 1;
    j->file_path = calloc(n + 1, sizeof(char *));
    j->file_sha = calloc(n + 1, sizeof(*j->file_sha));
    j->file_size = calloc(n + 1, sizeof(uint64_t));
    if (!j->file_path || !j->file_sha || !j->file_size)
        r.failed = 1;
    for (uint64_t i = 0; !r.failed && i < n; i++) {
        char path[1100];
        record_get_str(&r, path, sizeof(path));
        j->file_path[i] = strdup(path);
        j->file_count = i + 1;
        record_get(&r, j->file_sha[i], MF_SHA256_BYTES);
        j->file_size[i] = record_get_u64(&r);
    }
    snprintf(j->scene_path, sizeof(j->scene_path), "%s/scene/%s", j->dir, j->scene_rel);
    return close_in(&r, "job.rec", why, why_len);
}

/* Reads n floats into a new array at *out; returns 1 on failure. */
static int load_floats(struct record_in *r, float **out, size_t n)
{
    *out = malloc(n * sizeof(float));
    if (*out == NULL)
        return 1;
    record_get(r, *out, n * sizeof(float));
    return r->failed;
}

int record_prep_save(const struct job *j)
{
    const struct mf_engine_prep *p = &j->prep;
    struct record_buf b = {0};
    record_put_u64(&b, PREP_MAGIC);
    record_put_u64(&b, sizeof(j->setup));
    record_put(&b, &j->setup, sizeof(j->setup));
    int dims[4] = {p->width, p->height, p->chains, p->groups};
    record_put(&b, dims, sizeof(dims));
    uint64_t counts[4] = {p->replay_mismatches, p->reseeded_chains, p->direct_samples,
                          p->direct_refined};
    record_put(&b, counts, sizeof(counts));
    double times[2] = {p->direct_seconds, p->direct_mean_se};
    record_put(&b, times, sizeof(times));
    record_put(&b, &p->caustic_on, sizeof(p->caustic_on));
    record_put(&b, &p->caustic, CAUSTIC_RECORD_BYTES);
    record_put(&b, &p->caustic_relmse, sizeof(p->caustic_relmse));
    /* The plan, its item names as text (they are static strings). */
    record_put_u64(&b, sizeof(p->plan));
    record_put(&b, &p->plan, sizeof(p->plan));
    for (int i = 0; i < p->plan.count && i < MF_PLAN_ITEMS; i++)
        record_put_str(&b, p->plan.item[i].name);
    /* The pool's result: no weights (the chains' starts carry theirs). */
    const struct mf_pool *pool = &p->pool;
    record_put_u64(&b, (uint64_t)pool->classes);
    double pd[6] = {pool->b, pool->se, pool->cov, pool->ess, pool->max_share, pool->zero_fraction};
    record_put(&b, pd, sizeof(pd));
    record_put_u64(&b, pool->total);
    record_put_u64(&b, pool->pilot_total);
    record_put(&b, &pool->seconds, sizeof(double));
    for (int c = 0; c < pool->classes; c++) {
        const struct mf_pool_class *k = &pool->cls[c];
        record_put_u64(&b, (uint64_t)k->depth);
        record_put_u64(&b, k->count);
        record_put_u64(&b, k->first);
        record_put(&b, &k->b, sizeof(double));
        record_put(&b, &k->se, sizeof(double));
    }
    record_put_u64(&b, sizeof(*p->seeds));
    record_put(&b, p->seeds, p->seeds ? (size_t)p->chains * sizeof(*p->seeds) : 0);
    size_t floats = (size_t)p->width * (size_t)p->height * 3;
    record_put_u64(&b, p->direct != NULL);
    if (p->direct)
        record_put(&b, p->direct, floats * sizeof(float));
    record_put_u64(&b, p->direct_var != NULL);
    if (p->direct_var)
        record_put(&b, p->direct_var, floats / 3 * sizeof(float));
    record_put_u64(&b, p->scale_rel2 != NULL);
    if (p->scale_rel2)
        record_put(&b, p->scale_rel2, floats / 3 * sizeof(float));
    for (int c = 0; c < pool->classes; c++)
        record_put(&b, &pool->cls[c].ess, sizeof(double));
    return save(j, "prep.rec", &b);
}

int record_prep_load(struct job *j, char *why, size_t why_len)
{
    struct mf_engine_prep *p = &j->prep;
    struct record_in r;
    int rc = open_in_either(j, "prep.rec", &r, PREP_MAGIC, PREP_MAGIC_NO_VAR, why, why_len);
    if (rc < 0)
        return rc;
    int older = rc == 1;
    record_expect(&r, sizeof(j->setup));
    record_get(&r, &j->setup, sizeof(j->setup));
    int dims[4];
    record_get(&r, dims, sizeof(dims));
    p->width = dims[0];
    p->height = dims[1];
    p->chains = dims[2];
    p->groups = dims[3];
    if (p->width < 1 || p->height < 1 || p->width > 16384 || p->height > 16384 || p->groups < 1 ||
        p->groups > 256 || p->chains < p->groups || p->chains > (1 << 24))
        r.failed = 1;
    uint64_t counts[4];
    record_get(&r, counts, sizeof(counts));
    p->replay_mismatches = counts[0];
    p->reseeded_chains = counts[1];
    p->direct_samples = counts[2];
    p->direct_refined = counts[3];
    double times[2];
    record_get(&r, times, sizeof(times));
    p->direct_seconds = times[0];
    p->direct_mean_se = times[1];
    record_get(&r, &p->caustic_on, sizeof(p->caustic_on));
    record_get(&r, &p->caustic, CAUSTIC_RECORD_BYTES);
    record_get(&r, &p->caustic_relmse, sizeof(p->caustic_relmse));
    record_expect(&r, sizeof(p->plan));
    record_get(&r, &p->plan, sizeof(p->plan));
    if (p->plan.count < 0 || p->plan.count > MF_PLAN_ITEMS)
        r.failed = 1;
    for (int i = 0; !r.failed && i < p->plan.count; i++) {
        record_get_str(&r, j->plan_name[i], sizeof(j->plan_name[i]));
        p->plan.item[i].name = j->plan_name[i];
    }
    struct mf_pool *pool = &p->pool;
    uint64_t classes = record_get_u64(&r);
    if (r.failed || classes < 1 || classes > 1024)
        r.failed = 1;
    else
        pool->cls = calloc(classes, sizeof(*pool->cls));
    pool->classes = pool->cls ? (int)classes : 0;
    double pd[6];
    record_get(&r, pd, sizeof(pd));
    pool->b = pd[0];
    pool->se = pd[1];
    pool->cov = pd[2];
    pool->ess = pd[3];
    pool->max_share = pd[4];
    pool->zero_fraction = pd[5];
    pool->total = record_get_u64(&r);
    pool->pilot_total = record_get_u64(&r);
    record_get(&r, &pool->seconds, sizeof(double));
    for (int c = 0; c < pool->classes; c++) {
        struct mf_pool_class *k = &pool->cls[c];
        k->depth = (int)record_get_u64(&r);
        k->count = record_get_u64(&r);
        k->first = record_get_u64(&r);
        record_get(&r, &k->b, sizeof(double));
        record_get(&r, &k->se, sizeof(double));
        /* Only the tail pass's classes hold no samples (engine/tail.h). */
        if (k->count == 0 && pool->tail_depth == 0)
            pool->tail_depth = k->depth;
    }
    record_expect(&r, sizeof(*p->seeds));
    if (!r.failed)
        p->seeds = calloc((size_t)p->chains, sizeof(*p->seeds));
    if (p->seeds)
        record_get(&r, p->seeds, (size_t)p->chains * sizeof(*p->seeds));
    else
        r.failed = 1;
    if (!r.failed && record_get_u64(&r)) {
        size_t floats = (size_t)p->width * (size_t)p->height * 3;
        p->direct = malloc(floats * sizeof(float));
        if (p->direct)
            record_get(&r, p->direct, floats * sizeof(float));
        else
            r.failed = 1;
    }
    if (!older && !r.failed && record_get_u64(&r))
        r.failed = load_floats(&r, &p->direct_var, (size_t)p->width * (size_t)p->height);
    if (!older && !r.failed && record_get_u64(&r))
        r.failed = load_floats(&r, &p->scale_rel2, (size_t)p->width * (size_t)p->height);
    for (int c = 0; !older && !r.failed && c < pool->classes; c++)
        record_get(&r, &pool->cls[c].ess, sizeof(double));
    if (older && !r.failed)
        mf_log_warn("coordinator: job %s: prep.rec predates the separate pass's per-pixel "
                    "variance and the pool's per-pixel errors; the job's error estimate counts "
                    "the first as 0 (unknown) and the second as one global se(b*) / b*",
                    j->id);
    return close_in(&r, "prep.rec", why, why_len);
}
