#include "render/film.h"

#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "base/array.h"
#include "base/error.h"

int mf_film_init(struct mf_film *film, int width, int height)
{
    film->rgb = NULL;
    if (width <= 0 || height <= 0)
        return MF_EINVAL;
    film->width = width;
    film->height = height;
    film->nonfinite = 0;
    size_t n = (size_t)width * (size_t)height * 3;
    if (n > SIZE_MAX / sizeof(double))
        return MF_ENOMEM;
    /* Written, not calloc'd: a fresh mapping's pages are the shared zero
     * page until written, and a splat reads its pixel before it writes, so
     * every page's first splat would fault twice and the second fault's
     * copy-on-write flushes the page from every thread's TLB (an IPI per
     * page: 10 % of a 1024x1024 job's time in a profile). mf_alloc_film
     * (cache lines; huge pages for large films), because compilers turn
     * malloc and memset into calloc. */
    film->rgb = mf_alloc_film(n * sizeof(double));
    if (film->rgb == NULL)
        return MF_ENOMEM;
    memset(film->rgb, 0, n * sizeof(double));
    return 0;
}

void mf_film_close(struct mf_film *film)
{
    free(film->rgb);
    film->rgb = NULL;
}

void mf_film_clear(struct mf_film *film)
{
    memset(film->rgb, 0, (size_t)film->width * (size_t)film->height * 3 * sizeof(double));
    film->nonfinite = 0;
}

static void add_at(struct mf_film *film, int px, int py, struct mf_rgb v)
{
    double *d = film->rgb + 3 * ((size_t)py * (size_t)film->width + (size_t)px);
    d[0] += (double)v.r;
    d[1] += (double)v.g;
    d[2] += (double)v.b;
}

int mf_film_splat_pixel(struct mf_film *film, int px, int py, struct mf_rgb v)
{
    if (!mf_rgb_is_finite(v)) {
        film->nonfinite++;
        return 1;
    }
    add_at(film, px, py, v);
    return 0;
}

int mf_film_splat(struct mf_film *film, float x, float y, struct mf_rgb v)
{
    if (!mf_rgb_is_finite(v)) {
        film->nonfinite++;
        return 1;
    }
    if (!(x >= 0.0f && y >= 0.0f))
        return 0;
    int px = (int)x, py = (int)y;
    if (px < film->width && py < film->height)
        add_at(film, px, py, v);
    return 0;
}

void mf_film_splat_all(struct mf_film *film, const struct mf_splats *s, float scale)
{
    for (size_t i = 0; i < s->count; i++)
        mf_film_splat(film, s->items[i].x, s->items[i].y, mf_rgb_scale(s->items[i].value, scale));
}

void mf_splat_queue_init(struct mf_splat_queue *q, struct mf_film *film)
{
    q->film = film;
    q->head = q->count = 0;
}

static void queue_apply(const struct mf_splat_queue *q, unsigned slot)
{
    double *d = q->at[slot];
    d[0] += (double)q->value[slot][0];
    d[1] += (double)q->value[slot][1];
    d[2] += (double)q->value[slot][2];
}

/* The checks of mf_film_splat, then the slot: when the queue is full its
 * oldest splat is added first, and the new one takes its place. */
static void queue_push(struct mf_splat_queue *q, float x, float y, struct mf_rgb v)
{
    struct mf_film *film = q->film;
    if (!mf_rgb_is_finite(v)) {
        film->nonfinite++;
        return;
    }
    if (!(x >= 0.0f && y >= 0.0f))
        return;
    int px = (int)x, py = (int)y;
    if (px >= film->width || py >= film->height)
        return;
    double *d = film->rgb + 3 * ((size_t)py * (size_t)film->width + (size_t)px);
    /* The three sums may straddle two cache lines. */
    __builtin_prefetch(d, 1, 3);
    __builtin_prefetch(d + 2, 1, 3);
    unsigned slot = q->head;
    if (q->count == MF_SPLAT_QUEUE)
        queue_apply(q, slot);
    else
        q->count++;
    q->at[slot] = d;
    q->value[slot][0] = v.r;
    q->value[slot][1] = v.g;
    q->value[slot][2] = v.b;
    q->head = (slot + 1) % MF_SPLAT_QUEUE;
}

void mf_splat_queue_all(struct mf_splat_queue *q, const struct mf_splats *s, float scale)
{
    for (size_t i = 0; i < s->count; i++)
        queue_push(q, s->items[i].x, s->items[i].y, mf_rgb_scale(s->items[i].value, scale));
}

void mf_splat_queue_flush(struct mf_splat_queue *q)
{
    unsigned first = (q->head + MF_SPLAT_QUEUE - q->count) % MF_SPLAT_QUEUE;
    for (unsigned i = 0; i < q->count; i++)
        queue_apply(q, (first + i) % MF_SPLAT_QUEUE);
    q->head = q->count = 0;
}

void mf_film_add(struct mf_film *dst, const struct mf_film *src)
{
    size_t n = (size_t)dst->width * (size_t)dst->height * 3;
    for (size_t i = 0; i < n; i++)
        dst->rgb[i] += src->rgb[i];
    dst->nonfinite += src->nonfinite;
}

void mf_film_take(struct mf_film *film, float *out)
{
    size_t n = (size_t)film->width * (size_t)film->height * 3;
    for (size_t i = 0; i < n; i++)
        out[i] = (float)film->rgb[i];
    memset(film->rgb, 0, n * sizeof(double));
}

void mf_film_to_float(const struct mf_film *film, double scale, float *out)
{
    size_t n = (size_t)film->width * (size_t)film->height * 3;
    for (size_t i = 0; i < n; i++)
        out[i] = (float)(film->rgb[i] * scale);
}

double mf_film_mean_luminance(const struct mf_film *film, double scale)
{
    size_t n = (size_t)film->width * (size_t)film->height;
    double sum = 0.0;
    for (size_t i = 0; i < n; i++) {
        const double *d = film->rgb + 3 * i;
        sum += 0.2126 * d[0] + 0.7152 * d[1] + 0.0722 * d[2];
    }
    return sum * scale / (double)n;
}

int mf_splats_push(struct mf_splats *s, float x, float y, struct mf_rgb value)
{
    if (mf_array_reserve((void **)&s->items, &s->cap, s->count + 1, sizeof(*s->items)) < 0)
        return MF_ENOMEM;
    s->items[s->count].x = x;
    s->items[s->count].y = y;
    s->items[s->count].value = value;
    s->count++;
    return 0;
}

void mf_splats_close(struct mf_splats *s)
{
    free(s->items);
    s->items = NULL;
    s->count = s->cap = 0;
}
