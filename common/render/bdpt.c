#include "render/bdpt.h"

#include <stdlib.h>
#include <string.h>

#include "base/array.h"
#include "base/error.h"
#include "render/bsdf.h"
#include "render/light.h"
#include "render/ray.h"
#include "render/surface.h"

#include "bdpt_mis.h"

int mf_bdpt_create(struct mf_bdpt **out, const struct mf_bdpt_options *opt)
{
    if (opt->max_depth < 0)
        return MF_EINVAL;
    /* Each render thread has one, read and written every sample: in cache
     * lines of its own, or another thread's writes to a neighbouring
     * allocation stall this one's reads (in a profile of the embedded farm,
     * a tenth of the chains' time in this function's first loads, in some
     * runs and not others, as the heap's layout fell). */
    struct mf_bdpt *b = mf_alloc_lines(sizeof(*b));
    if (b == NULL)
        return MF_ENOMEM;
    b->opt = *opt;
    b->max_camera = opt->max_depth + 2;
    b->max_light = opt->max_depth + 1;
    b->camera = mf_alloc_lines((size_t)b->max_camera * sizeof(struct vertex));
    b->light = mf_alloc_lines((size_t)b->max_light * sizeof(struct vertex));
    b->camera_mat = mf_alloc_lines((size_t)b->max_camera * sizeof(struct mf_material));
    b->light_mat = mf_alloc_lines((size_t)b->max_light * sizeof(struct mf_material));
    if (b->camera == NULL || b->light == NULL || b->camera_mat == NULL || b->light_mat == NULL) {
        mf_bdpt_destroy(b);
        return MF_ENOMEM;
    }
    *out = b;
    return 0;
}

void mf_bdpt_destroy(struct mf_bdpt *b)
{
    if (b == NULL)
        return;
    free(b->camera);
    free(b->light);
    free(b->camera_mat);
    free(b->light_mat);
    free(b);
}

/* Extends a subpath from path[-1] along dir; returns the vertices added.
 * scratch[i] receives path[i]'s material when it is textured.
 *
 * The densities stored for MIS are evaluated from the vertex positions with
 * vertex_pdf(), exactly as mis_connection() re-evaluates them at connections,
 * rather than taken from the sampled directions: then every strategy's
 * density ratios use bit-identical factors and the weights of a path sum to
 * one to rounding, even for short edges in corners where a direction
 * rebuilt from two nearby points differs from the sampled one. */
/* A camera path that left the scene along dir ends on a vertex at infinity
 * (path[k]), so that the s = 0 strategy collects the environment. */
static void escape_vertex(const struct mf_scene *s, struct mf_v3 dir, struct mf_rgb beta, int k,
                          struct vertex *path)
{
    struct vertex *v = &path[k], *prev = v - 1;
    memset(v, 0, sizeof(*v));
    v->type = V_LIGHT;
    v->at_inf = 1;
    v->w_inf = dir;
    v->p = prev->p;
    v->light = -1;
    v->beta = beta;
    if (k > 0)
        vertex_pdf_both(s, prev, prev - 1, v, &v->pdf_fwd, &(prev - 1)->pdf_rev);
    else
        v->pdf_fwd = vertex_pdf(s, prev, NULL, v);
}

static int random_walk(struct mf_path_ctx *ctx, struct mf_sampler *sampler, enum mf_stream stream,
                       struct mf_v3 dir, struct mf_rgb beta, int max_vertices,
                       enum mf_transport mode, int rr_depth, struct vertex *path,
                       struct mf_material *scratch)
{
    const struct mf_scene *s = ctx->scene;
    int bounces = 0;
    struct vertex *prev = path - 1;
    struct mf_v3 o = mf_ray_offset(prev->p, prev->n, prev->err, dir);
    while (bounces < max_vertices) {
        struct mf_hit hit;
        if (!mf_bvh_intersect(ctx->bvh, o, dir, INFINITY, &hit, &ctx->stats)) {
            if (mode == MF_TRANSPORT_RADIANCE && s->env_count > 0)
                escape_vertex(s, dir, beta, bounces++, path);
            break;
        }
        struct vertex *v = &path[bounces];
        prev = v - 1;
        const struct mf_material *mat = mf_surface_material(s, &hit, &scratch[bounces]);
        v->mat = mat;
        v->type = V_SURFACE;
        v->at_inf = 0;
        v->p = hit.p;
        v->n = hit.n;
        v->err = hit.err;
        /* The frame and wo_local from locals, then stored: reading them
         * back from the vertex just written made the loads wait on the
         * stores (partly overlapping, so not forwarded). */
        struct mf_v3 wo_world = mf_v3_neg(dir);
        struct mf_frame frame = mf_surface_frame(s, &hit);
        struct mf_v3 wo_local = mf_frame_to_local(&frame, wo_world);
        v->wo = wo_world;
        v->frame = frame;
        v->wo_local = wo_local;
        v->beta = beta;
        v->light = hit.light;
        v->delta = mf_bsdf_is_delta(mat);
        v->pdf_rev = 0.0f;
        struct link e = link_back(v, prev);
        if (bounces > 0) {
            struct mf_v3 lb = mf_frame_to_local(&prev->frame, e.w);
            v->pdf_fwd = convert_link(mf_bsdf_pdf(prev->mat, prev->back_local, lb), &e);
            (prev - 1)->pdf_rev =
                convert_back(mf_bsdf_pdf(prev->mat, lb, prev->back_local), prev, prev - 1);
        } else if (prev->type == V_CAMERA) {
            v->pdf_fwd = convert_link(mf_camera_pdf_dir(&s->camera, e.w), &e);
        } else {
            v->pdf_fwd = pdf_light_link(s, prev, v, &e);
        }
        if (++bounces >= max_vertices)
            break;
        /* Four numbers a vertex, used or not (the layout stays fixed); the
         * roulette's only where it can stop the walk. */
        float u[4];
        unsigned used = mf_bsdf_sample_used(mat) | (bounces >= rr_depth ? 8u : 0u);
        mf_sampler_next_used(sampler, stream, u, 4, used);
        const struct mf_frame *fr = &v->frame;
        struct mf_v3 wo = v->wo_local;
        struct mf_bsdf_sample bs;
        if (!mf_bsdf_sample(mat, wo, u[0], u[1], u[2], mode, &bs))
            break;
        struct mf_rgb w = mf_rgb_scale(bs.f, fabsf(bs.wi.z) / bs.pdf);
        dir = mf_frame_to_world(fr, bs.wi);
        if (mode == MF_TRANSPORT_IMPORTANCE)
            w = mf_rgb_scale(w, mf_surface_adjoint(v->wo, dir, fr->n, v->n));
        beta = mf_rgb_mul(beta, w);
        if (mf_rgb_is_black(beta))
            break;
        /* Roulette is compensated in beta; the MIS densities leave it out,
         * which keeps the weights a partition of unity. */
        if (bounces >= rr_depth) {
            float q = fminf(1.0f, mf_rgb_max(w));
            if (!(u[3] < q))
                break;
            beta = mf_rgb_scale(beta, 1.0f / q);
        }
        o = mf_ray_offset(v->p, v->n, v->err, dir);
    }
    return bounces;
}

/* `pairs` 2D choices u[0..2 pairs - 1], then a light choice u[2 pairs] and
 * a pad number u[2 pairs + 1], so that each 2D choice is one of the
 * sampler's stratified pairs and the stream stays even; pairs <= 2. With
 * one light the choice is not looked at, and the pad never is. */
static void paired_numbers(const struct mf_scene *s, struct mf_sampler *sampler,
                           enum mf_stream stream, float *u, int pairs)
{
    unsigned used = (1u << (2 * pairs)) - 1u;
    if (s->light_count > 1)
        used |= 1u << (2 * pairs);
    mf_sampler_next_used(sampler, stream, u, 2 * pairs + 2, used);
}

/* At most max_vertices vertices, the camera included. */
static int camera_subpath(struct mf_bdpt *b, struct mf_path_ctx *ctx, struct mf_sampler *sampler,
                          float rx, float ry, int max_vertices)
{
    const struct mf_camera *cam = &ctx->scene->camera;
    struct vertex *v = &b->camera[0];
    memset(v, 0, sizeof(*v));
    v->type = V_CAMERA;
    v->p = cam->position;
    v->beta = mf_rgb(1, 1, 1);
    v->light = -1;
    struct mf_v3 dir = mf_camera_direction(cam, rx, ry);
    return 1 + random_walk(ctx, sampler, MF_STREAM_CAMERA, dir, v->beta, max_vertices - 1,
                           MF_TRANSPORT_RADIANCE, b->opt.rr_depth, b->camera + 1,
                           b->camera_mat + 1);
}

/* A light path from a light at infinity: a direction from the light, then
 * a parallel ray from a uniform point of the disk that covers the scene. */
static int light_subpath_infinite(struct mf_bdpt *b, struct mf_path_ctx *ctx,
                                  struct mf_sampler *sampler, int li, float pmf, const float u[4],
                                  int max_vertices)
{
    const struct mf_scene *s = ctx->scene;
    const struct mf_light *l = &s->lights[li];
    float pdf_dir;
    struct mf_v3 w = mf_light_sample_infinite(l, u[2], u[3], &pdf_dir);
    struct mf_rgb le = mf_light_infinite_radiance(l, w);
    if (!(pdf_dir > 0.0f) || mf_rgb_is_black(le))
        return 0;
    struct vertex *v = &b->light[0];
    memset(v, 0, sizeof(*v));
    v->type = V_LIGHT;
    v->at_inf = 1;
    v->w_inf = w;
    v->p = mf_light_disk_point(s, w, u[0], u[1]);
    v->light = li;
    v->beta = le;
    v->pdf_fwd = pdf_light_origin(s, v);
    struct mf_rgb beta = mf_rgb_scale(le, 1.0f / (pmf * mf_light_pdf_disk(s) * pdf_dir));
    return 1 + random_walk(ctx, sampler, MF_STREAM_LIGHT, mf_v3_neg(w), beta, max_vertices - 1,
                           MF_TRANSPORT_IMPORTANCE, b->opt.rr_depth, b->light + 1,
                           b->light_mat + 1);
}

/* At most max_vertices vertices, the light included; 0 draws nothing. */
static int light_subpath(struct mf_bdpt *b, struct mf_path_ctx *ctx, struct mf_sampler *sampler,
                         int max_vertices)
{
    if (max_vertices <= 0)
        return 0;
    const struct mf_scene *s = ctx->scene;
    float u[6];
    paired_numbers(s, sampler, MF_STREAM_LIGHT, u, 2);
    float pmf;
    int li = mf_light_choose(s, u[4], &pmf);
    if (li < 0 || pmf == 0.0f)
        return 0;
    const struct mf_light *l = &s->lights[li];
    if (mf_light_at_infinity(l))
        return light_subpath_infinite(b, ctx, sampler, li, pmf, u, max_vertices);
    struct mf_light_point lp;
    mf_light_sample_point(s, l, u[0], u[1], &lp);
    float pdf_dir;
    struct mf_v3 dir = mf_light_sample_dir(l, lp.n, u[2], u[3], &pdf_dir);
    struct mf_rgb le = mf_light_emitted(l, lp.n, dir);
    if (pdf_dir == 0.0f || mf_rgb_is_black(le))
        return 0;
    struct vertex *v = &b->light[0];
    memset(v, 0, sizeof(*v));
    v->type = V_LIGHT;
    v->p = lp.p;
    v->n = lp.n;
    v->err = lp.err;
    v->light = li;
    v->beta = le;
    v->pdf_fwd = pmf * lp.pdf_area;
    float cos_l = on_surface(v) ? fabsf(mf_v3_dot(lp.n, dir)) : 1.0f;
    struct mf_rgb beta = mf_rgb_scale(le, cos_l / (v->pdf_fwd * pdf_dir));
    return 1 + random_walk(ctx, sampler, MF_STREAM_LIGHT, dir, beta, max_vertices - 1,
                           MF_TRANSPORT_IMPORTANCE, b->opt.rr_depth, b->light + 1,
                           b->light_mat + 1);
}

/* How far off its surface's plane rounding can put a vertex. */
static float err_band(const struct vertex *v)
{
    return (fabsf(v->n.x) + fabsf(v->n.y) + fabsf(v->n.z)) * v->err;
}

/* Geometry term with visibility from a towards a vertex at infinity along
 * w: only a's cosine, and the ray must leave the scene. */
static float geometry_infinite(struct mf_path_ctx *ctx, const struct vertex *a, struct mf_v3 w)
{
    float g = on_surface(a) ? fabsf(mf_v3_dot(a->n, w)) : 1.0f;
    if (g == 0.0f)
        return 0.0f;
    struct mf_v3 o = mf_ray_offset(a->p, a->n, a->err, w);
    if (mf_bvh_occluded(ctx->bvh, o, w, INFINITY, &ctx->stats))
        return 0.0f;
    return g;
}

/* Geometry term with visibility between two vertices. When edge is not
 * NULL and the term is not 0, it receives the edge from c to a (its
 * direction and squared length), as link_back would compute it. */
static float geometry(struct mf_path_ctx *ctx, const struct vertex *a, const struct vertex *c,
                      struct link *edge)
{
    if (c->at_inf)
        return geometry_infinite(ctx, a, c->w_inf);
    struct mf_v3 d = mf_v3_sub(a->p, c->p);
    float dist2 = mf_v3_length_sq(d);
    if (dist2 == 0.0f)
        return 0.0f;
    struct mf_v3 w = mf_v3_scale(d, 1.0f / sqrtf(dist2));
    if (edge != NULL) {
        edge->w = w;
        edge->dist2 = dist2;
    }
    float g = 1.0f / dist2;
    /* A vertex inside the other's rounding band lies on its plane: the two
     * faces of one zero-thickness wall see each other only along it, with
     * cosines made of rounding error, so nothing is carried (else a light
     * shut in a box of single walls leaks). */
    float band = err_band(a) + err_band(c);
    if ((on_surface(a) && fabsf(mf_v3_dot(a->n, d)) <= band) ||
        (on_surface(c) && fabsf(mf_v3_dot(c->n, d)) <= band))
        return 0.0f;
    if (on_surface(a))
        g *= fabsf(mf_v3_dot(a->n, w));
    if (on_surface(c))
        g *= fabsf(mf_v3_dot(c->n, w));
    if (g == 0.0f)
        return 0.0f;
    struct mf_v3 o = mf_ray_offset(a->p, a->n, a->err, mf_v3_neg(w));
    struct mf_v3 t = mf_ray_offset(c->p, c->n, c->err, mf_v3_sub(o, c->p));
    if (mf_bvh_occluded(ctx->bvh, o, mf_v3_sub(t, o), MF_RAY_SHADOW_END, &ctx->stats))
        return 0.0f;
    return g;
}

/* s = 1 towards a light at infinity: a sampled direction, with the
 * estimate Le / (pmf pdf_dir) in solid angle, times f, the cosine at pt and
 * visibility out of the scene. */
static struct mf_rgb connect_infinite(struct mf_path_ctx *ctx, const struct vertex *pt, int li,
                                      float pmf, const float u[2], struct vertex *sampled,
                                      struct mis_ends *ends)
{
    const struct mf_scene *s = ctx->scene;
    const struct mf_light *l = &s->lights[li];
    float pdf_dir;
    struct mf_v3 w = mf_light_sample_infinite(l, u[0], u[1], &pdf_dir);
    if (!(pdf_dir > 0.0f))
        return mf_rgb(0, 0, 0);
    memset(sampled, 0, sizeof(*sampled));
    sampled->type = V_LIGHT;
    sampled->at_inf = 1;
    sampled->w_inf = w;
    sampled->p = pt->p;
    sampled->light = li;
    sampled->pdf_fwd = pdf_light_origin(s, sampled);
    struct mf_rgb le = mf_light_infinite_radiance(l, w);
    sampled->beta = mf_rgb_scale(le, 1.0f / (pmf * pdf_dir));
    struct mf_rgb f = vertex_f(pt, sampled, MF_TRANSPORT_RADIANCE, &ends->p_to_q);
    ends->has_p = 1;
    struct mf_rgb c = mf_rgb_mul(mf_rgb_mul(pt->beta, f), sampled->beta);
    if (mf_rgb_is_black(c))
        return c;
    return mf_rgb_scale(c, geometry(ctx, pt, sampled, NULL));
}

/* s = 1: connect camera vertex pt to a freshly sampled light point. */
static struct mf_rgb connect_light(struct mf_bdpt *b, struct mf_path_ctx *ctx,
                                   struct mf_sampler *sampler, int nt, struct vertex *sampled,
                                   struct mis_ends *ends)
{
    const struct mf_scene *s = ctx->scene;
    const struct vertex *pt = &b->camera[nt - 1];
    float u[4];
    paired_numbers(s, sampler, MF_STREAM_CONNECT, u, 1);
    if (!connectible(pt))
        return mf_rgb(0, 0, 0);
    float pmf;
    int li = mf_light_choose(s, u[2], &pmf);
    if (li < 0 || pmf == 0.0f)
        return mf_rgb(0, 0, 0);
    const struct mf_light *l = &s->lights[li];
    if (mf_light_at_infinity(l))
        return connect_infinite(ctx, pt, li, pmf, u, sampled, ends);
    struct mf_light_point lp;
    mf_light_sample_point(s, l, u[0], u[1], &lp);
    memset(sampled, 0, sizeof(*sampled));
    sampled->type = V_LIGHT;
    sampled->p = lp.p;
    sampled->n = lp.n;
    sampled->err = lp.err;
    sampled->light = li;
    sampled->pdf_fwd = pmf * lp.pdf_area;
    struct mf_v3 w = mf_v3_normalize(mf_v3_sub(lp.p, pt->p));
    struct mf_rgb le = mf_light_emitted(l, lp.n, mf_v3_neg(w));
    /* Area-measure estimate: Le / (pmf * pdf_area), times f and G. */
    sampled->beta = mf_rgb_scale(le, 1.0f / sampled->pdf_fwd);
    struct mf_rgb f = vertex_f(pt, sampled, MF_TRANSPORT_RADIANCE, &ends->p_to_q);
    ends->has_p = 1;
    struct mf_rgb c = mf_rgb_mul(mf_rgb_mul(pt->beta, f), sampled->beta);
    if (mf_rgb_is_black(c))
        return c;
    ends->has_light_edge = 1;
    return mf_rgb_scale(c, geometry(ctx, pt, sampled, &ends->light_edge));
}

/* t = 1: connect light vertex qs to the pinhole; sets the raster point. */
static struct mf_rgb connect_camera(struct mf_bdpt *b, struct mf_path_ctx *ctx, int ns,
                                    struct vertex *sampled, struct mis_ends *ends, float *rx,
                                    float *ry)
{
    const struct mf_scene *s = ctx->scene;
    const struct vertex *qs = &b->light[ns - 1];
    if (!connectible(qs))
        return mf_rgb(0, 0, 0);
    struct mf_v3 w = mf_v3_normalize(mf_v3_sub(qs->p, s->camera.position));
    if (!mf_camera_raster(&s->camera, w, rx, ry))
        return mf_rgb(0, 0, 0);
    memset(sampled, 0, sizeof(*sampled));
    sampled->type = V_CAMERA;
    sampled->p = s->camera.position;
    sampled->light = -1;
    /* The pinhole is not a surface, so geometry() leaves out its cosine:
     * fold it in here, with We. */
    float we;
    mf_camera_on_image(&s->camera, w, &we, &ends->camera_pdf);
    ends->has_camera = 1;
    we *= mf_v3_dot(w, s->camera.frame.n);
    sampled->beta = mf_rgb(we, we, we);
    /* s >= 2 here (s = t = 1 is never used), so qs is a surface. */
    struct mf_rgb f = vertex_f(qs, sampled, MF_TRANSPORT_IMPORTANCE, &ends->q_to_p);
    ends->has_q = 1;
    struct mf_rgb c = mf_rgb_mul(mf_rgb_mul(qs->beta, f), sampled->beta);
    if (mf_rgb_is_black(c))
        return c;
    return mf_rgb_scale(c, geometry(ctx, qs, sampled, NULL));
}

/* General s >= 2, t >= 2 connection. */
static struct mf_rgb connect_inner(struct mf_bdpt *b, struct mf_path_ctx *ctx, int ns, int nt,
                                   struct mis_ends *ends)
{
    const struct vertex *qs = &b->light[ns - 1], *pt = &b->camera[nt - 1];
    if (!connectible(qs) || !connectible(pt))
        return mf_rgb(0, 0, 0);
    /* toward(pt, qs) is toward(qs, pt) negated, to the bit: the difference
     * of the two points and its length are the same either way. */
    struct mf_v3 w = toward(qs, pt);
    ends->q_to_p = mf_frame_to_local(&qs->frame, w);
    ends->p_to_q = mf_frame_to_local(&pt->frame, mf_v3_neg(w));
    ends->has_q = ends->has_p = 1;
    struct mf_rgb fq = vertex_f_dir(qs, w, ends->q_to_p, MF_TRANSPORT_IMPORTANCE);
    struct mf_rgb fp = vertex_f_dir(pt, mf_v3_neg(w), ends->p_to_q, MF_TRANSPORT_RADIANCE);
    struct mf_rgb c = mf_rgb_mul(mf_rgb_mul(qs->beta, fq), mf_rgb_mul(fp, pt->beta));
    if (mf_rgb_is_black(c))
        return c;
    return mf_rgb_scale(c, geometry(ctx, qs, pt, NULL));
}

/* s = 0: the camera subpath's last vertex is on an emitter, or escaped
 * into the environment. */
static struct mf_rgb connect_none(struct mf_bdpt *b, const struct mf_scene *s, int nt)
{
    const struct vertex *pt = &b->camera[nt - 1];
    if (pt->at_inf)
        return mf_rgb_mul(pt->beta, mf_light_escaped(s, pt->w_inf));
    if (pt->type != V_SURFACE || pt->light < 0)
        return mf_rgb(0, 0, 0);
    struct mf_rgb le = mf_light_emitted(&s->lights[pt->light], pt->n, pt->wo);
    return mf_rgb_mul(pt->beta, le);
}

/* Whether the path of strategy (ns, nt) belongs to the caustic pass
 * (render/caustic.h): its scattering vertices are camera[1 .. nt-1] and
 * then light[ns-1 .. 1] (camera[0] and light[0], or the emitter a camera
 * path ended on for ns = 0, are its ends). */
static int path_delta(const struct mf_bdpt *b, int ns, int nt, int x)
{
    const struct vertex *v = x < nt ? &b->camera[x] : &b->light[ns - 1 - (x - nt)];
    return v->type == V_SURFACE && v->delta;
}

static int owned_by_caustic_pass(const struct mf_bdpt *b, int ns, int nt)
{
    int last = ns + nt - 2, x = 1; /* x_1 .. x_last scatter */
    while (x <= last && path_delta(b, ns, nt, x))
        x++;
    return x >= 2 && x + 1 <= last && path_delta(b, ns, nt, x + 1);
}

static int wanted(const struct mf_bdpt *b, int ns, int nt)
{
    return b->opt.only_s < 0 || b->opt.only_t < 0 || (ns == b->opt.only_s && nt == b->opt.only_t);
}

/* Strategy (ns, nt), MIS-weighted; *px, *py is where it lands. The s = 1
 * strategy draws from the connection stream even when its result is not
 * wanted, so that every strategy sees the same numbers. Whether the caustic
 * pass owns the path depends on the subpaths' inner vertices alone, so it
 * is asked before the connection traces a shadow ray. */
static struct mf_rgb connect(struct mf_bdpt *b, struct mf_path_ctx *ctx, struct mf_sampler *sampler,
                             int ns, int nt, float *px, float *py)
{
    const struct mf_scene *s = ctx->scene;
    struct vertex sampled; /* filled in by connect_light and connect_camera */
    struct mis_ends ends = {.has_q = 0, .has_p = 0, .has_camera = 0, .has_light_edge = 0};
    struct mf_rgb c;
    if (b->opt.caustic_pass && owned_by_caustic_pass(b, ns, nt)) {
        if (ns == 1) {
            float u[4];
            paired_numbers(s, sampler, MF_STREAM_CONNECT, u, 1);
        }
        return mf_rgb(0, 0, 0);
    }
    if (ns == 0)
        c = connect_none(b, s, nt);
    else if (ns == 1)
        c = connect_light(b, ctx, sampler, nt, &sampled, &ends);
    else if (!wanted(b, ns, nt))
        return mf_rgb(0, 0, 0);
    else if (nt == 1)
        c = connect_camera(b, ctx, ns, &sampled, &ends, px, py);
    else
        c = connect_inner(b, ctx, ns, nt, &ends);
    if (mf_rgb_is_black(c) || !wanted(b, ns, nt))
        return mf_rgb(0, 0, 0);
    return mf_rgb_scale(c, mis_weight(b, s, b->light, b->camera, &sampled, &ends, ns, nt));
}

int mf_bdpt_sample(struct mf_bdpt *b, struct mf_path_ctx *ctx, struct mf_sampler *sampler, float rx,
                   float ry, struct mf_splats *out)
{
    out->count = 0;
    int nc = camera_subpath(b, ctx, sampler, rx, ry, b->max_camera);
    int nl = light_subpath(b, ctx, sampler, b->max_light);
    struct mf_rgb here = mf_rgb(0, 0, 0);
    int rc = 0;
    for (int nt = 1; nt <= nc; nt++) {
        for (int ns = b->opt.skip_s0 ? 1 : 0; ns <= nl; ns++) {
            int depth = nt + ns - 2;
            if ((ns == 1 && nt == 1) || depth < b->opt.min_depth || depth > b->opt.max_depth)
                continue;
            float px = rx, py = ry;
            struct mf_rgb c = connect(b, ctx, sampler, ns, nt, &px, &py);
            if (mf_rgb_is_black(c))
                continue;
            if (nt == 1)
                rc |= mf_splats_push(out, px, py, c);
            else
                here = mf_rgb_add(here, c);
        }
    }
    if (!mf_rgb_is_black(here))
        rc |= mf_splats_push(out, rx, ry, here);
    return rc < 0 ? MF_ENOMEM : 0;
}

int mf_bdpt_sample_strategy(struct mf_bdpt *b, struct mf_path_ctx *ctx, struct mf_sampler *sampler,
                            float rx, float ry, int ns, int nt, struct mf_splats *out)
{
    out->count = 0;
    if (nt < 1 || ns < 0 || (ns == 1 && nt == 1) || nt > b->max_camera || ns > b->max_light ||
        ns + nt - 2 > b->opt.max_depth)
        return MF_EINVAL;
    /* For s = 1 (t = 1) the connection samples its own light (camera)
     * vertex and reads nothing of light[0] (camera[0]), so that subpath is
     * not sampled: its numbers are not read, and a light subpath that
     * could not start does not take the strategy down with it. */
    int nc = nt > 1 ? camera_subpath(b, ctx, sampler, rx, ry, nt) : 1;
    int nl = ns > 1 ? light_subpath(b, ctx, sampler, ns) : ns;
    if (nc < nt || nl < ns)
        return 0;
    float px = rx, py = ry;
    int saved_s = b->opt.only_s, saved_t = b->opt.only_t;
    b->opt.only_s = ns;
    b->opt.only_t = nt;
    struct mf_rgb c = connect(b, ctx, sampler, ns, nt, &px, &py);
    b->opt.only_s = saved_s;
    b->opt.only_t = saved_t;
    if (mf_rgb_is_black(c))
        return 0;
    return mf_splats_push(out, px, py, c);
}

/* Rebuilds, from camera[0..n-1], the light subpath that strategy s would
 * have sampled: the same points in reverse, with the densities swapped. */
static void reverse_tail(struct mf_bdpt *b, const struct mf_scene *s, int n, int ns)
{
    for (int j = 0; j < ns; j++) {
        const struct vertex *c = &b->camera[n - 1 - j];
        struct vertex *v = &b->light[j];
        *v = *c;
        v->pdf_rev = c->pdf_fwd;
        if (j == 0) {
            v->type = V_LIGHT;
            v->delta = 0;
            v->pdf_fwd = pdf_light_origin(s, v);
        } else {
            v->wo = toward(v, &b->light[j - 1]);
            v->wo_local = mf_frame_to_local(&v->frame, v->wo);
            link_back(v, &b->light[j - 1]);
            v->pdf_fwd = j == 1 ? pdf_light(s, &b->light[0], v) : c->pdf_rev;
        }
    }
}

int mf_bdpt_path_mis_weights(struct mf_bdpt *b, struct mf_path_ctx *ctx, struct mf_sampler *sampler,
                             float rx, float ry, double *weights)
{
    const struct mf_scene *s = ctx->scene;
    int nc = camera_subpath(b, ctx, sampler, rx, ry, b->max_camera);
    int k = 1;
    while (k < nc && b->camera[k].light < 0 && !b->camera[k].at_inf)
        k++;
    if (k >= nc || mf_rgb_is_black(connect_none(b, s, k + 1)))
        return 0;
    int n = k + 1;
    for (int ns = 0; ns < n; ns++) {
        int nt = n - ns;
        weights[ns] = 0.0;
        if (ns == 1 && nt == 1)
            continue;
        reverse_tail(b, s, n, ns);
        /* light[0] is a light, which connects even at infinity. */
        if (ns > 0 &&
            ((ns > 1 && !connectible(&b->light[ns - 1])) || !connectible(&b->camera[nt - 1])))
            continue;
        const struct vertex *sampled = ns == 1 ? &b->light[0] : &b->camera[0];
        struct mis_ends none = {.has_q = 0, .has_p = 0, .has_camera = 0, .has_light_edge = 0};
        weights[ns] = mis_weight(b, s, b->light, b->camera, sampled, &none, ns, nt);
    }
    return n;
}
