#include "engine/pool.h"

#include <math.h>
#include <stdatomic.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "base/clock.h"
#include "base/error.h"
#include "base/fanout.h"

void mf_pool_options_init(struct mf_pool_options *opt)
{
    memset(opt, 0, sizeof(*opt));
    opt->rel_error = 0.01;
    opt->min = 4096;
    opt->max = 4000000;
    opt->pilot = 1024;
    opt->threads = 1;
}

/* With a budget: the pilot's first samples per class, and the fewest any
 * class keeps when the pool proper is cut to fit. */
enum { POOL_PILOT_START = 64, POOL_MIN_CLASS = 16 };

struct fill_job {
    const struct mf_mlt_setup *setup;
    struct mf_mlt_worker *worker;
    struct mf_pool_class *cls;
    size_t from, to; /* sample indices to evaluate */
    atomic_size_t *next;
    const atomic_int *cancel;
};

/* The pixel of a pool sample's splat (an MMLT sample has one), or
 * UINT32_MAX when it has none. */
static uint32_t splat_pixel(const struct mf_mlt_setup *setup, const struct mf_splats *s, float w)
{
    if (!(w > 0.0f) || s->count == 0)
        return UINT32_MAX;
    /* Compared as floats first: a NaN or huge position cannot be cast. */
    float fx = s->items[0].x, fy = s->items[0].y;
    if (!(fx >= 0.0f && fy >= 0.0f && fx < (float)setup->width && fy < (float)setup->height))
        return UINT32_MAX;
    int x = (int)fx, y = (int)fy;
    if (x >= setup->width || y >= setup->height)
        return UINT32_MAX;
    return (uint32_t)y * (uint32_t)setup->width + (uint32_t)x;
}

static void *on_fill_start(void *arg)
{
    struct fill_job *j = arg;
    struct mf_pss pss;
    memset(&pss, 0, sizeof(pss));
    for (;;) {
        size_t i0 = atomic_fetch_add(j->next, 1024);
        if (i0 >= j->to || (j->cancel && atomic_load(j->cancel)))
            break;
        size_t i1 = i0 + 1024 < j->to ? i0 + 1024 : j->to;
        for (size_t i = i0; i < i1; i++) {
            j->cls->w[i] =
                mf_mlt_pool_weight(j->worker, j->setup, &pss, j->cls->depth, j->cls->first + i);
            if (j->cls->pixel)
                j->cls->pixel[i] = splat_pixel(j->setup, &j->worker->prop, j->cls->w[i]);
        }
    }
    return NULL;
}

/* Evaluates samples [from, to) of a class on all threads; MF_ECANCELLED
 * when cancel was set meanwhile. */
static int fill(const struct mf_mlt_setup *setup, struct mf_mlt_worker *const *workers, int threads,
                const atomic_int *cancel, struct mf_pool_class *cls, size_t from, size_t to)
{
    atomic_size_t next = from;
    struct fill_job jobs[MF_FANOUT_MAX];
    int n = threads < MF_FANOUT_MAX ? threads : MF_FANOUT_MAX;
    for (int t = 0; t < n; t++)
        jobs[t] = (struct fill_job){setup, workers[t], cls, from, to, &next, cancel};
    mf_fan_out(n, on_fill_start, jobs, sizeof(jobs[0]));
    return cancel && atomic_load(cancel) ? MF_ECANCELLED : 0;
}

static void class_stats(struct mf_pool_class *c)
{
    if (c->count == 0) { /* a class left to the tail pass */
        c->b = c->se = c->ess = 0.0;
        return;
    }
    double s = 0.0, s2 = 0.0;
    for (size_t i = 0; i < c->count; i++) {
        s += (double)c->w[i];
        s2 += (double)c->w[i] * (double)c->w[i];
    }
    double n = (double)c->count;
    c->b = s / n;
    double var = n > 1 ? (s2 - s * s / n) / (n - 1) : 0.0;
    c->se = sqrt(fmax(var, 0.0) / n);
    c->ess = s2 > 0.0 ? s * s / s2 : 0.0;
}

/* Room for n samples; with_pixels also keeps each sample's pixel. */
static int grow(struct mf_pool_class *c, size_t n, int with_pixels)
{
    if (n == 0 || n > SIZE_MAX / sizeof(float))
        return MF_ENOMEM; /* n * sizeof(float) would wrap */
    float *w = realloc(c->w, n * sizeof(float));
    if (w == NULL)
        return MF_ENOMEM;
    c->w = w;
    if (with_pixels) {
        uint32_t *px = realloc(c->pixel, n * sizeof(uint32_t));
        if (px == NULL)
            return MF_ENOMEM;
        c->pixel = px;
    }
    return 0;
}

/* The mean of a class's non-zero weights (0 when it has none). */
static double nonzero_mean(const struct mf_pool_class *c)
{
    double s = 0.0;
    size_t n = 0;
    for (size_t i = 0; i < c->count; i++)
        if (c->w[i] != 0.0f) {
            s += (double)c->w[i];
            n++;
        }
    return n ? s / (double)n : 0.0;
}

/* A class's standard deviation for the allocation. A class the pilot found
 * empty is not known to be empty: deep paths can carry light that a small
 * pilot misses (measured on the published coffee scene: depths 8 to 17 had
 * no hit in 1024 samples each and hold 3.4 % of the image), and a class
 * estimated as 0 gets no chain at all. Its sd is bounded as if it held up
 * to 3 / n non-zero weights (the rule of three at 95 %) of the size the
 * nearest shallower non-empty class has, which deeper paths rarely exceed. */
static double planning_sd(const struct mf_pool *p, int k, double *b)
{
    const struct mf_pool_class *c = &p->cls[k];
    *b = c->b;
    if (c->b > 0.0 || c->count == 0)
        return c->se * sqrt((double)c->count);
    double w = 0.0;
    for (int j = k - 1; j >= 0 && w == 0.0; j--)
        w = nonzero_mean(&p->cls[j]);
    double q = fmin(3.0 / (double)c->count, 1.0);
    *b = w * q; /* the same bound on its mean */
    return w * sqrt(q * (1.0 - q));
}

/* The side of the square regions shares are counted in: about 256
 * samples to a region on average, never under 16 pixels. */
static int share_region_side(size_t samples, int width, int height)
{
    double per = 256.0 * (double)width * (double)height / fmax((double)samples, 1.0);
    int side = (int)ceil(sqrt(per));
    return side > 16 ? side : 16;
}

/* The square regions shares are counted in, and each class's light in
 * them (its weights over its count, by the pixels its samples splat into):
 * light[k * count + q] for class k and region q (rx across), total[q] the
 * classes' sum. */
struct regions {
    int side, rx, ry;
    size_t count;
    double *light, *total;
};

static void regions_close(struct regions *g)
{
    free(g->light);
    g->light = g->total = NULL;
}

/* The regions for `samples` pool samples over the image: 0, or MF_EINVAL
 * with one class (nothing to share) and MF_ENOMEM without memory; g's
 * arrays are NULL then, and regions_close is still safe. */
static int regions_init(const struct mf_pool *p, int width, int height, size_t samples,
                        struct regions *g)
{
    size_t pixels = (size_t)width * (size_t)height;
    g->side = share_region_side(samples, width, height);
    g->rx = (width + g->side - 1) / g->side;
    g->ry = (height + g->side - 1) / g->side;
    g->count = (size_t)g->rx * (size_t)g->ry;
    g->light = p->classes > 1 ? calloc(g->count * ((size_t)p->classes + 1), sizeof(double)) : NULL;
    g->total = g->light ? g->light + g->count * (size_t)p->classes : NULL;
    if (g->light == NULL)
        return p->classes > 1 ? MF_ENOMEM : MF_EINVAL;
    for (int k = 0; k < p->classes; k++) {
        const struct mf_pool_class *c = &p->cls[k];
        double *lk = g->light + g->count * (size_t)k;
        for (size_t i = 0; c->pixel && i < c->count; i++) {
            if (c->pixel[i] == UINT32_MAX || c->pixel[i] >= pixels)
                continue;
            int x = (int)(c->pixel[i] % (uint32_t)width), y = (int)(c->pixel[i] / (uint32_t)width);
            size_t q = (size_t)(y / g->side) * (size_t)g->rx + (size_t)(x / g->side);
            lk[q] += (double)c->w[i] / (double)c->count;
        }
        for (size_t q = 0; q < g->count; q++)
            g->total[q] += lk[q];
    }
    return 0;
}

void mf_pool_scale_rel2(const struct mf_pool *p, int width, int height, float *rel2)
{
    size_t pixels = (size_t)width * (size_t)height;
    double whole = p->b > 0.0 ? (p->se / p->b) * (p->se / p->b) : 0.0;
    struct regions g;
    /* Per region: the sum over classes of (se_d / b_d)^2 times the square
     * of the class's light there. */
    double *weighted = NULL;
    if (regions_init(p, width, height, p->total, &g) == 0)
        weighted = calloc(g.count, sizeof(double));
    if (weighted == NULL) {
        for (size_t q = 0; q < pixels; q++)
            rel2[q] = (float)whole;
        regions_close(&g);
        return;
    }
    for (int k = 0; k < p->classes; k++) {
        const struct mf_pool_class *c = &p->cls[k];
        const double *lk = g.light + g.count * (size_t)k;
        double r2 = c->b > 0.0 ? (c->se / c->b) * (c->se / c->b) : 0.0;
        for (size_t q = 0; q < g.count; q++)
            weighted[q] += r2 * lk[q] * lk[q];
    }
    for (int y = 0; y < height; y++)
        for (int x = 0; x < width; x++) {
            size_t q = (size_t)(y / g.side) * (size_t)g.rx + (size_t)(x / g.side);
            double t = g.total[q];
            double v = t > 0.0 ? weighted[q] / (t * t) : whole;
            rel2[(size_t)y * (size_t)width + (size_t)x] = (float)v;
        }
    free(weighted);
    regions_close(&g);
}

/* Each class's concentration c_d from the pilot: the mean over the image
 * of the square of its share of the light, sum over regions of (area /
 * pixels) share^2. A class spread like the whole image has c_d = (b_d /
 * b*)^2; one that makes all the light of a tenth of the image and none
 * elsewhere, 0.1. A class with no pilot light is taken as spread (b is
 * its planning bound, planning_sd). */
static void concentration(const struct mf_pool *p, int width, int height, const double *b,
                          double *c)
{
    double bsum = 0.0;
    size_t samples = 0;
    for (int k = 0; k < p->classes; k++) {
        bsum += b[k];
        samples += p->cls[k].count;
        c[k] = 0.0;
    }
    struct regions g;
    int have = regions_init(p, width, height, samples, &g) == 0;
    for (int k = 0; k < p->classes; k++) {
        double spread = bsum > 0.0 ? (b[k] / bsum) * (b[k] / bsum) : 0.0;
        if (!have || p->cls[k].b <= 0.0) {
            c[k] = p->classes == 1 ? 1.0 : spread;
            continue;
        }
        for (int ry0 = 0; ry0 < g.ry; ry0++)
            for (int rx0 = 0; rx0 < g.rx; rx0++) {
                size_t q = (size_t)ry0 * (size_t)g.rx + (size_t)rx0;
                if (!(g.total[q] > 0.0))
                    continue;
                int w = width - rx0 * g.side < g.side ? width - rx0 * g.side : g.side;
                int h = height - ry0 * g.side < g.side ? height - ry0 * g.side : g.side;
                double share = g.light[g.count * (size_t)k + q] / g.total[q];
                c[k] += (double)w * (double)h / ((double)width * (double)height) * share * share;
            }
    }
    regions_close(&g);
}

/* Pool sizes per class from the pilot, for the image rather than for b*
 * alone. A class's b* error moves its light in every pixel it reaches by
 * the same relative amount (mf_pool_scale_rel2), so the image's relMSE
 * from the pool is about sum_d (sd_d / b_d)^2 c_d / N_d (c_d as
 * concentration says). N_d proportional to (sd_d / b_d) sqrt(c_d)
 * minimises it, and the total is set so that it reaches rel_error^2, with
 * at least a quarter of the pilot per class. With one class, or classes
 * spread like the image, that is Neyman allocation for se(b*) / b* =
 * rel_error, the rule before; a class that carries most of a small part
 * of the image (measured on ../shared/scenes/coffee: the carafe's deep
 * paths) gets more than Neyman gave it. */
static void plan_sizes(const struct mf_pool *p, const struct mf_pool_options *opt, int width,
                       int height, size_t *sizes)
{
    int n = p->classes;
    double *sd = calloc(4 * (size_t)n, sizeof(double)), *b = sd ? sd + n : NULL;
    double *c = b ? b + n : NULL, *root = c ? c + n : NULL;
    size_t floor = opt->pilot / 4 > 0 ? opt->pilot / 4 : 1;
    if (sd == NULL) {
        for (int k = 0; k < n; k++)
            sizes[k] = floor > opt->min / (size_t)n ? floor : opt->min / (size_t)n;
        return;
    }
    for (int k = 0; k < n; k++)
        sd[k] = planning_sd(p, k, &b[k]);
    concentration(p, width, height, b, c);
    double sum = 0.0;
    for (int k = 0; k < n; k++) {
        root[k] = b[k] > 0.0 ? sd[k] / b[k] * sqrt(c[k]) : 0.0;
        sum += root[k];
    }
    double total = sum > 0.0 ? (sum / opt->rel_error) * (sum / opt->rel_error) : (double)opt->min;
    total = fmin(fmax(total, (double)opt->min), (double)opt->max);
    for (int k = 0; k < n; k++) {
        double share = sum > 0.0 ? root[k] / sum : 1.0 / n;
        size_t m = (size_t)ceil(total * share);
        sizes[k] = m > floor ? m : floor;
    }
    free(sd);
}

/* A depth class whose pilot found no light at all is planned from a
 * bound, not from its light, and where that light falls is unknown. Such
 * classes double their pilot, up to PILOT_GROWTH times opt->pilot, while
 * the pilot's time stays within a third of the budget (without one,
 * within 4 times what the pilot took so far). Classes with a few hits are
 * left as they are: on ../shared/scenes/cornell-box (256^2, 8 s) growing
 * every class with fewer than 4 took the pilot from 67 k to 330 k samples
 * and 9 % of the chains' mutations, for nothing. The pilot never enters
 * b*, so a size chosen from its weights biases nothing. */
enum { PILOT_GROWTH = 16 };

static int grow_thin_pilots(struct mf_pool *p, const struct mf_mlt_setup *setup,
                            struct mf_mlt_worker *const *workers, const struct mf_pool_options *opt,
                            double t0)
{
    double limit = opt->budget > 0 ? opt->budget / 3.0 : 4.0 * (mf_clock_now() - t0);
    size_t cap = PILOT_GROWTH * (opt->pilot > 0 ? opt->pilot : 1), drawn = 0;
    for (int k = 0; k < p->classes; k++) {
        class_stats(&p->cls[k]);
        drawn += p->cls[k].count;
    }
    int rc = 0, grown = 1;
    while (rc == 0 && grown) {
        grown = 0;
        for (int k = 0; k < p->classes && rc == 0; k++) {
            struct mf_pool_class *c = &p->cls[k];
            /* A doubling costs its count at the mean cost so far. */
            double now = mf_clock_now(), cost = (now - t0) / (double)drawn;
            if (c->count >= cap || c->b > 0.0 || now - t0 + cost * (double)c->count > limit)
                continue;
            size_t to = 2 * c->count < cap ? 2 * c->count : cap;
            if ((rc = grow(c, to, 1)) == 0) {
                rc = fill(setup, workers, opt->threads, opt->cancel, c, c->count, to);
                drawn += to - c->count;
                c->count = to;
                if (rc == 0) /* a cancelled fill leaves weights unwritten */
                    class_stats(c);
                grown = 1;
            }
        }
    }
    return rc;
}

/* Scales the planned sizes down, in proportion, to about `fits` samples in
 * all (what the rest of a budget allows at the pilot's speed), never below
 * POOL_MIN_CLASS per class. The sizes depend on the clock and the pilot,
 * never on the pool proper's own weights, so b* stays unbiased; a smaller
 * pool only widens its se(b*), which the report carries. */
static void fit_sizes(int classes, size_t *sizes, double fits)
{
    double total = 0.0;
    for (int k = 0; k < classes; k++)
        total += (double)sizes[k];
    if (!(total > fits))
        return;
    double f = fmax(fits, 0.0) / total;
    for (int k = 0; k < classes; k++) {
        size_t n = (size_t)floor((double)sizes[k] * f);
        sizes[k] = n > POOL_MIN_CLASS ? n : POOL_MIN_CLASS;
    }
}

/* The first depth class left to the tail pass (render/pt.h with a
 * minimum depth, engine/tail.h), or p->classes for none. From the deepest
 * class down, a class goes to the tail while its pool proper is expected
 * to rest on fewer than TAIL_MIN_ESS effective samples (the pilot's ESS
 * per sample times its planned size; a pilot with fewer than
 * TAIL_PILOT_ESS effective samples says nothing of that rate, since one
 * hit is one hit whatever the rate, and counts as none) and the tail's
 * pilot light stays under TAIL_MAX_SHARE of the pilot's. Such a class's b
 * rests on a few rare weights: unbiased, but so skewed that a typical job
 * holds less than its mean, and no chain carries light its class's b
 * does not (measured on ../shared/scenes/coffee at 154x192 in 7.5 s:
 * depths 7 to 17 rested on 0 to 5 effective samples each and held 0.0022
 * of b* on average over 12 jobs, against 0.0048 in one pool of 1 M
 * samples a class; the carafe came out dark). Path tracing reaches every
 * depth with every camera sample, so it carries such light with an
 * honest per-pixel variance. The rule reads the pilot only, never the
 * pool proper's weights, so b* stays unbiased for the classes that stay.
 * At least one class always stays. */
#define TAIL_MIN_ESS 10.0
#define TAIL_PILOT_ESS 4.0
#define TAIL_MAX_SHARE 0.1

static int tail_from(struct mf_pool *p, const size_t *sizes)
{
    double all = 0.0, tail = 0.0;
    for (int k = 0; k < p->classes; k++)
        all += p->cls[k].b;
    int k = p->classes;
    /* A pilot without light says nothing of where the light is: the
     * chains keep every class (planning_sd bounds the empty ones). */
    while (k > 1 && all > 0.0) {
        const struct mf_pool_class *c = &p->cls[k - 1];
        double rate = c->ess >= TAIL_PILOT_ESS ? c->ess / (double)c->count : 0.0;
        double expected = rate * (double)sizes[k - 1];
        if (expected >= TAIL_MIN_ESS || tail + c->b > TAIL_MAX_SHARE * all)
            break;
        tail += c->b;
        k--;
    }
    p->tail_share = all > 0.0 ? tail / all : 0.0;
    return k;
}

/* A class left to the tail pass: no samples, so b = 0 and no chain. */
static void empty_class(struct mf_pool_class *c)
{
    free(c->w);
    free(c->pixel);
    c->w = NULL;
    c->pixel = NULL;
    c->count = 0;
}

static void summarize(struct mf_pool *p)
{
    double sum = 0.0, sum2 = 0.0, biggest = 0.0, var_b = 0.0;
    size_t zeros = 0, total = 0;
    p->b = 0.0;
    for (int k = 0; k < p->classes; k++) {
        struct mf_pool_class *c = &p->cls[k];
        class_stats(c);
        p->b += c->b;
        var_b += c->se * c->se;
        for (size_t i = 0; i < c->count; i++) {
            /* Weights as they enter b*: w / N_d. */
            double w = (double)c->w[i] / (double)c->count;
            sum += w;
            sum2 += w * w;
            biggest = fmax(biggest, w);
            zeros += c->w[i] == 0.0f;
        }
        total += c->count;
    }
    p->se = sqrt(var_b);
    p->total = total;
    p->ess = sum2 > 0.0 ? sum * sum / sum2 : 0.0;
    p->max_share = sum > 0.0 ? biggest / sum : 0.0;
    p->zero_fraction = (double)zeros / (double)total;
    /* CoV of the weights in b* terms: sqrt(N / ESS - 1). */
    p->cov = p->ess > 0.0 ? sqrt(fmax((double)total / p->ess - 1.0, 0.0)) : 0.0;
}

int mf_pool_build(struct mf_pool *p, const struct mf_mlt_setup *setup,
                  struct mf_mlt_worker *const *workers, const struct mf_pool_options *opt)
{
    double t0 = mf_clock_now();
    memset(p, 0, sizeof(*p));
    int lo = setup->kind == MF_MLT_MMLT ? setup->min_depth : 0;
    p->classes = setup->kind == MF_MLT_MMLT ? setup->max_depth - setup->min_depth + 1 : 1;
    if (p->classes < 1)
        return MF_EINVAL;
    p->cls = calloc((size_t)p->classes, sizeof(*p->cls));
    size_t *sizes = calloc((size_t)p->classes, sizeof(size_t));
    if (p->cls == NULL || sizes == NULL) {
        free(sizes);
        mf_pool_close(p);
        return MF_ENOMEM;
    }
    int rc = 0;
    size_t first = opt->size ? opt->size : opt->pilot;
    if (opt->size == 0 && opt->budget > 0 && first > POOL_PILOT_START)
        first = POOL_PILOT_START;
    for (int k = 0; k < p->classes && rc == 0; k++) {
        struct mf_pool_class *c = &p->cls[k];
        c->depth = setup->kind == MF_MLT_MMLT ? lo + k : 0;
        if ((rc = grow(c, first, p->classes > 1)) == 0) {
            rc = fill(setup, workers, opt->threads, opt->cancel, c, 0, first);
            c->count = first;
        }
    }
    /* With a budget the pilot starts small and grows to opt->pilot only
     * while it fits in a third of the budget at the speed measured. */
    double cost = (mf_clock_now() - t0) / ((double)first * (double)p->classes);
    if (rc == 0 && opt->size == 0 && first < opt->pilot) {
        double room = opt->budget / 3.0 - (mf_clock_now() - t0);
        double fit = cost > 0.0 ? room / (cost * (double)p->classes) : (double)opt->pilot;
        size_t more = (size_t)fmin(fmax(fit, 0.0), (double)opt->pilot);
        size_t to = first + more < opt->pilot ? first + more : opt->pilot;
        for (int k = 0; k < p->classes && rc == 0 && to > first; k++) {
            struct mf_pool_class *c = &p->cls[k];
            if ((rc = grow(c, to, p->classes > 1)) == 0) {
                rc = fill(setup, workers, opt->threads, opt->cancel, c, first, to);
                c->count = to;
            }
        }
        cost = (mf_clock_now() - t0) / ((double)to * (double)p->classes);
    }
    if (rc == 0 && opt->size == 0 && p->classes > 1)
        rc = grow_thin_pilots(p, setup, workers, opt, t0);
    for (int k = 0; k < p->classes && rc == 0; k++)
        class_stats(&p->cls[k]);
    /* The pool proper is drawn afresh after the pilot (keys pilot, pilot +
     * 1, ...). Reusing the pilot would bias b*: a class whose pilot found
     * nothing would keep its estimate of 0, one whose pilot found light
     * would be diluted by more samples, and E[b*] would fall short. With
     * fresh samples every class's mean is unbiased whatever size the pilot
     * chose. */
    if (rc == 0 && opt->size == 0) {
        plan_sizes(p, opt, setup->width, setup->height, sizes);
        if (opt->budget > 0 && cost > 0.0)
            fit_sizes(p->classes, sizes, (opt->budget - (mf_clock_now() - t0)) / cost);
        int tail = opt->tail && p->classes > 1 ? tail_from(p, sizes) : p->classes;
        p->tail_depth = tail < p->classes ? p->cls[tail].depth : 0;
        double t1 = mf_clock_now();
        size_t total = 0;
        for (int k = 0; k < p->classes && rc == 0; k++) {
            struct mf_pool_class *c = &p->cls[k];
            c->first = c->count;
            p->pilot_total += c->count;
            if (k >= tail) {
                empty_class(c);
                continue;
            }
            if ((rc = grow(c, sizes[k], p->classes > 1)) == 0) {
                c->count = sizes[k];
                rc = fill(setup, workers, opt->threads, opt->cancel, c, 0, sizes[k]);
                total += sizes[k];
            }
        }
        /* With time to spare (opt->seconds, a share of a time budget) every
         * class keeps doubling, in the proportions the pilot chose. When to
         * stop depends on the clock, never on the weights, so b* stays
         * unbiased, and a longer job carries a smaller b* error. A doubling
         * costs about what all the fresh samples so far cost. */
        while (rc == 0 && opt->seconds > 0 && 2 * total <= opt->max) {
            double now = mf_clock_now();
            if (now + (now - t1) > t0 + opt->seconds)
                break;
            for (int k = 0; k < tail && rc == 0; k++) {
                struct mf_pool_class *c = &p->cls[k];
                if ((rc = grow(c, 2 * c->count, p->classes > 1)) == 0) {
                    rc = fill(setup, workers, opt->threads, opt->cancel, c, c->count, 2 * c->count);
                    c->count *= 2;
                }
            }
            total *= 2;
        }
    }
    free(sizes);
    if (rc < 0) {
        mf_pool_close(p);
        return rc;
    }
    summarize(p);
    p->seconds = mf_clock_now() - t0;
    return 0;
}

void mf_pool_close(struct mf_pool *p)
{
    if (p->cls)
        for (int k = 0; k < p->classes; k++) {
            free(p->cls[k].w);
            free(p->cls[k].pixel);
        }
    free(p->cls);
    memset(p, 0, sizeof(*p));
}

int mf_pool_resample(const double *w, size_t n, size_t m, double xi, uint64_t *out)
{
    double total = 0.0;
    for (size_t i = 0; i < n; i++)
        total += w[i];
    if (!(total > 0.0) || m == 0)
        return MF_EINVAL;
    double cum = 0.0;
    size_t i = 0;
    for (size_t k = 0; k < m; k++) {
        double target = ((double)k + xi) / (double)m * total;
        /* Never stop on a zero weight: move on while cum has not passed. */
        while (i < n && (cum + w[i] <= target || w[i] == 0.0)) {
            cum += w[i];
            i++;
        }
        if (i >= n) {
            /* Rounding at the very end: take the last non-zero weight. */
            size_t j = n;
            while (j > 0 && w[j - 1] == 0.0)
                j--;
            i = j - 1;
        }
        out[k] = i;
    }
    return 0;
}
