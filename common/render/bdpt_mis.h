/* BDPT's path vertices, their densities, and the MIS weight of a strategy,
 * for bdpt.c alone (the subpaths and connections are there). Everything
 * here is static inline and included by that one file, so the hot path
 * inlines it exactly as before it was split out. */
#ifndef MF_RENDER_BDPT_MIS_H
#define MF_RENDER_BDPT_MIS_H

#include <math.h>

#include "render/bdpt.h"
#include "render/bsdf.h"
#include "render/light.h"
#include "render/surface.h"

enum vertex_type { V_CAMERA, V_LIGHT, V_SURFACE };

/* One subpath vertex. pdf_fwd is the area density of this vertex as its
 * subpath sampled it; pdf_rev is the area density with which the other
 * direction would have (filled in by the next vertex, or at connection).
 *
 * A vertex at infinity (as in pbrt's BDPT) is a V_LIGHT with at_inf set: a
 * light path's origin on an environment or distant light, the light of an
 * s = 1 connection towards one, or where a camera path escaped the scene
 * (light -1: all the environments). Its densities are per steradian, the
 * next vertex's density from it is that of the disk its paths start on
 * (pbrt's pdfPos), and its p is only a ray origin on that disk. */
struct vertex {
    enum vertex_type type;
    int delta;
    int at_inf;
    struct mf_v3 w_inf; /* at_inf: unit direction from the scene towards it */
    struct mf_v3 p, n;  /* n is zero off surfaces (pinhole, point light) */
    float err;
    struct mf_v3 wo;       /* surfaces: unit direction towards the previous vertex */
    struct mf_frame frame; /* surfaces: the shading frame, built once */
    struct mf_v3 wo_local; /* wo in that frame */
    /* Surfaces: the edge back to the vertex before this one on its subpath
     * (link_back), as toward() and convert_density() would rebuild it from
     * the two points: toward(this, before) in this frame, and the factors
     * convert_density(pdf, this, before) applies. */
    struct mf_v3 back_local;
    float back_cos, back_dist2;
    struct mf_rgb beta;
    float pdf_fwd, pdf_rev;
    int32_t light; /* V_LIGHT: the light; V_SURFACE: the emitter hit, or -1 */
    /* Surfaces: the material with its textures looked up, borrowed from the
     * scene or, when textured, from the subpath's scratch entry for this
     * vertex (a pointer, so that building and copying a vertex copies no
     * material). */
    const struct mf_material *mat;
};

struct mf_bdpt {
    struct mf_bdpt_options opt;
    struct vertex *camera, *light;
    /* Textured materials evaluated at camera[i] and light[i]. */
    struct mf_material *camera_mat, *light_mat;
    int max_camera, max_light;
};

static inline int on_surface(const struct vertex *v)
{
    return v->n.x != 0.0f || v->n.y != 0.0f || v->n.z != 0.0f;
}

static inline int is_delta_light(const struct mf_scene *s, const struct vertex *v)
{
    return v->type == V_LIGHT && v->light >= 0 && mf_light_is_delta(&s->lights[v->light]);
}

/* A vertex at infinity is never a subpath's end to connect from. */
static inline int connectible(const struct vertex *v)
{
    return !v->at_inf && (v->type != V_SURFACE || !v->delta);
}

/* Unit direction from a towards b. */
static inline struct mf_v3 toward(const struct vertex *a, const struct vertex *b)
{
    if (b->at_inf)
        return b->w_inf;
    if (a->at_inf)
        return mf_v3_neg(a->w_inf);
    return mf_v3_normalize(mf_v3_sub(b->p, a->p));
}

/* Solid angle to area density at `to`; a vertex at infinity keeps the
 * density per steradian. */
static inline float convert_density(float pdf, const struct vertex *from, const struct vertex *to)
{
    if (to->at_inf)
        return pdf;
    struct mf_v3 d = mf_v3_sub(to->p, from->p);
    float dist2 = mf_v3_length_sq(d);
    if (dist2 == 0.0f)
        return 0.0f;
    if (on_surface(to))
        pdf *= fabsf(mf_v3_dot(to->n, d)) / sqrtf(dist2);
    return pdf / dist2;
}

/* The edge from a vertex to the next one on its subpath, as toward() and
 * convert_density() see it: w = toward(before, next), and convert_density
 * of a density at before towards next multiplies by cos_next and divides
 * by dist2 (when dist2 is not 0 and next is on a surface). */
struct link {
    struct mf_v3 w;
    float dist2, cos_next;
};

/* Links surface vertex v to the vertex before it on its subpath: keeps
 * v's back_local, back_cos and back_dist2 and returns the edge towards v.
 * Each is computed with the operations toward() and convert_density() use
 * on the same points (the reverse difference negates the forward one
 * exactly, so its squared length is the same), so the same bits. */
static inline struct link link_back(struct vertex *v, const struct vertex *before)
{
    struct link e;
    if (before->at_inf) {
        /* dist2 and the factors are not read: a density towards infinity
         * stays per steradian, and the one from it is pdf_light's. */
        e.w = mf_v3_neg(before->w_inf);
        e.dist2 = 1.0f;
        e.cos_next = fabsf(mf_v3_dot(v->n, e.w));
        v->back_local = mf_frame_to_local(&v->frame, before->w_inf);
        v->back_cos = v->back_dist2 = 1.0f;
        return e;
    }
    struct mf_v3 d = mf_v3_sub(v->p, before->p), back = mf_v3_sub(before->p, v->p);
    float dist2 = mf_v3_length_sq(d), l = sqrtf(dist2);
    e.w = l > 0.0f ? mf_v3_scale(d, 1.0f / l) : d;
    e.dist2 = dist2;
    /* v is a hit: a triangle's normal is zero only when its edges' cross
     * product is (no area, which Embree does not hit), so the cosine that
     * convert_density() applies where on_surface holds is applied. Testing
     * on_surface here as well cost 43 instructions a mutation (measured). */
    e.cos_next = fabsf(mf_v3_dot(v->n, d)) / l;
    v->back_local = mf_frame_to_local(&v->frame, l > 0.0f ? mf_v3_scale(back, 1.0f / l) : back);
    v->back_cos = fabsf(mf_v3_dot(before->n, back)) / l;
    v->back_dist2 = dist2;
    return e;
}

/* convert_density(pdf, before, next) along the edge e from before to the
 * surface vertex next that link_back linked. */
static inline float convert_link(float pdf, const struct link *e)
{
    if (e->dist2 == 0.0f)
        return 0.0f;
    return pdf * e->cos_next / e->dist2;
}

/* convert_density(pdf, v, before) for surface vertex v and the vertex
 * before it, from what link_back kept. */
static inline float convert_back(float pdf, const struct vertex *v, const struct vertex *before)
{
    if (before->at_inf)
        return pdf;
    if (v->back_dist2 == 0.0f)
        return 0.0f;
    if (on_surface(before))
        pdf *= v->back_cos;
    return pdf / v->back_dist2;
}

/* The BSDF at surface vertex v from its wo towards `next`, with the
 * shading-normal factor that geometry()'s geometric cosine leaves out: a
 * camera-side vertex carries |w.ns| / |w.ng| (its cosine is the shading
 * one), a light-side one |wo.ns| / |wo.ng| (the adjoint BSDF's correction,
 * Veach's thesis, section 5.3). Both are 1 without shading normals. */
static inline struct mf_rgb vertex_f_dir(const struct vertex *v, struct mf_v3 w, struct mf_v3 wl,
                                         enum mf_transport mode)
{
    struct mf_rgb f = mf_bsdf_eval(v->mat, v->wo_local, wl, mode);
    struct mf_v3 side = mode == MF_TRANSPORT_RADIANCE ? w : v->wo;
    float cos_s = mode == MF_TRANSPORT_RADIANCE ? wl.z : v->wo_local.z;
    float cos_g = fabsf(mf_v3_dot(side, v->n));
    if (!(cos_g > 0.0f))
        return mf_rgb(0, 0, 0);
    return mf_rgb_scale(f, fabsf(cos_s) / cos_g);
}

/* vertex_f_dir with w = toward(v, next) in world and local form: a
 * connection computes them once and hands the local one to mis_weight. */
static inline struct mf_rgb vertex_f(const struct vertex *v, const struct vertex *next,
                                     enum mf_transport mode, struct mf_v3 *wl_out)
{
    struct mf_v3 w = toward(v, next);
    *wl_out = mf_frame_to_local(&v->frame, w);
    return vertex_f_dir(v, w, *wl_out, mode);
}

/* Area density at `next` of light vertex v emitting towards it. From
 * infinity that is the density of the disk the light's paths start on,
 * projected onto next's surface. */
static inline float pdf_light(const struct mf_scene *s, const struct vertex *v,
                              const struct vertex *next)
{
    if (v->at_inf) {
        float pdf = mf_light_pdf_disk(s);
        return on_surface(next) ? pdf * fabsf(mf_v3_dot(next->n, v->w_inf)) : pdf;
    }
    struct mf_v3 d = mf_v3_sub(next->p, v->p);
    float dist2 = mf_v3_length_sq(d);
    if (dist2 == 0.0f)
        return 0.0f;
    struct mf_v3 w = mf_v3_scale(d, 1.0f / sqrtf(dist2));
    float pdf = mf_light_pdf_dir(&s->lights[v->light], v->n, w) / dist2;
    if (on_surface(next))
        pdf *= fabsf(mf_v3_dot(next->n, w));
    return pdf;
}

/* pdf_light(s, v, next) with the edge from v to next that link_back
 * computed (its w is pdf_light's direction, from the same difference and
 * length). */
static inline float pdf_light_link(const struct mf_scene *s, const struct vertex *v,
                                   const struct vertex *next, const struct link *e)
{
    if (v->at_inf)
        return pdf_light(s, v, next);
    if (e->dist2 == 0.0f)
        return 0.0f;
    float pdf = mf_light_pdf_dir(&s->lights[v->light], v->n, e->w) / e->dist2;
    if (on_surface(next))
        pdf *= fabsf(mf_v3_dot(next->n, e->w));
    return pdf;
}

/* Density of choosing v's point as a light subpath origin. At infinity,
 * the density per steradian of its direction: that of all environments
 * together (a camera path escaping sees their sum), or a distant light's
 * choice alone (a delta, which no MIS ratio adds). */
static inline float pdf_light_origin(const struct mf_scene *s, const struct vertex *v)
{
    if (v->at_inf) {
        if (v->light >= 0 && s->lights[v->light].type == MF_LIGHT_DISTANT)
            return mf_light_pmf(s, v->light);
        return mf_light_pdf_escaped(s, v->w_inf);
    }
    const struct mf_light *l = &s->lights[v->light];
    return mf_light_pmf(s, v->light) * mf_light_pdf_point(l);
}

/* Area density at `next` of v sampling it, having arrived from prev. */
static inline float vertex_pdf(const struct mf_scene *s, const struct vertex *v,
                               const struct vertex *prev, const struct vertex *next)
{
    if (v->type == V_LIGHT)
        return pdf_light(s, v, next);
    struct mf_v3 wn = toward(v, next);
    float pdf;
    if (v->type == V_CAMERA) {
        pdf = mf_camera_pdf_dir(&s->camera, wn);
    } else {
        struct mf_v3 wp = toward(v, prev);
        pdf =
            mf_bsdf_pdf(v->mat, mf_frame_to_local(&v->frame, wp), mf_frame_to_local(&v->frame, wn));
    }
    return convert_density(pdf, v, next);
}

/* vertex_pdf_both at a surface v whose direction towards b is known in
 * v's frame (lb, computed from toward(v, b) as below); a is the vertex
 * before v on its subpath, whose edge to v link_back kept. */
static inline void surface_pdf_both(const struct vertex *v, const struct vertex *a,
                                    const struct vertex *b, struct mf_v3 lb, float *to_b,
                                    float *to_a)
{
    struct mf_v3 la = v->back_local;
    *to_b = convert_density(mf_bsdf_pdf(v->mat, la, lb), v, b);
    *to_a = convert_back(mf_bsdf_pdf(v->mat, lb, la), v, a);
}

/* vertex_pdf(s, v, a, b) into *to_b and vertex_pdf(s, v, b, a) into *to_a,
 * where a is the vertex before v on its subpath. At a surface the two
 * share their directions and those directions' local forms, which are
 * computed once (the same operations, so the same bits as two calls). */
static inline void vertex_pdf_both(const struct mf_scene *s, const struct vertex *v,
                                   const struct vertex *a, const struct vertex *b, float *to_b,
                                   float *to_a)
{
    if (v->type != V_SURFACE) {
        *to_b = vertex_pdf(s, v, a, b);
        *to_a = vertex_pdf(s, v, b, a);
        return;
    }
    surface_pdf_both(v, a, b, mf_frame_to_local(&v->frame, toward(v, b)), to_b, to_a);
}

static inline double mis_power(const struct mf_bdpt *b, double r)
{
    return b->opt.mis == MF_MIS_POWER ? r * r : r;
}

static inline float remap0(float f)
{
    return f != 0.0f ? f : 1.0f;
}

/* The reverse densities that one connection changes: the two vertices on
 * each side of it, at the end (end) and the one before (before). */
struct mis_rev {
    float cam_end, cam_before, light_end, light_before;
};

/* The connection's direction at each end towards the other, in that end's
 * shading frame, as the connection's BSDF evaluation there computed it
 * (from toward(), so the same bits); has_q, has_p say which ends have one
 * (surfaces whose BSDF the connection evaluated). For t = 1, has_camera
 * says camera_pdf holds the sampled pinhole's solid-angle density towards
 * qs, computed with its importance from the same direction. */
struct mis_ends {
    struct mf_v3 q_to_p, p_to_q;
    int has_q, has_p, has_camera;
    float camera_pdf;
    /* s = 1 towards a light point: has_light_edge says light_edge holds
     * the edge from the sampled light vertex to pt, as the shadow ray's
     * geometry() computed it (pdf_light's direction and length). */
    int has_light_edge;
    struct link light_edge;
};

/* vertex_pdf_both(s, v, a, b, ...), with v's direction towards b in its
 * frame taken from *lb when has_lb. */
static inline void end_pdf_both(const struct mf_scene *s, const struct vertex *v,
                                const struct vertex *a, const struct vertex *b, int has_lb,
                                const struct mf_v3 *lb, float *to_b, float *to_a)
{
    if (has_lb)
        surface_pdf_both(v, a, b, *lb, to_b, to_a);
    else
        vertex_pdf_both(s, v, a, b, to_b, to_a);
}

/* Fills in the (up to four) reverse densities next to connection (ns, nt);
 * qs and pt are the connection's ends as the strategy sees them (the
 * sampled vertex for s = 1 or t = 1). */
static inline void mis_connection(const struct mf_scene *s, const struct vertex *qs,
                                  const struct vertex *qs_minus, const struct vertex *pt,
                                  const struct vertex *pt_minus, const struct mis_ends *ends,
                                  struct mis_rev *r)
{
    if (qs == NULL) {
        r->cam_end = pdf_light_origin(s, pt);
        if (pt_minus)
            r->cam_before = pdf_light(s, pt, pt_minus);
        return;
    }
    /* Each end's densities towards its two neighbours, in pairs. */
    if (qs_minus)
        end_pdf_both(s, qs, qs_minus, pt, ends->has_q, &ends->q_to_p, &r->cam_end,
                     &r->light_before);
    else
        r->cam_end = ends->has_light_edge ? pdf_light_link(s, qs, pt, &ends->light_edge)
                                          : vertex_pdf(s, qs, NULL, pt);
    if (pt_minus)
        end_pdf_both(s, pt, pt_minus, qs, ends->has_p, &ends->p_to_q, &r->light_end,
                     &r->cam_before);
    else
        r->light_end = ends->has_camera ? convert_density(ends->camera_pdf, pt, qs)
                                        : vertex_pdf(s, pt, NULL, qs);
}

/* The weight of strategy (s, t) for the path formed by light[0..s-1] and
 * camera[0..t-1], where `sampled` stands for light[0] (s = 1) or camera[0]
 * (t = 1). Every vertex keeps the forward and reverse densities its
 * subpath gave it; only the four reverse densities next to the connection
 * differ for this strategy, and the connection's ends count as non-delta.
 * Those are overrides read by the ratio walk: no vertex is written. */
static inline float mis_weight(const struct mf_bdpt *b, const struct mf_scene *s,
                               const struct vertex *light, const struct vertex *camera,
                               const struct vertex *sampled, const struct mis_ends *ends, int ns,
                               int nt)
{
    if (ns + nt == 2 || b->opt.mis == MF_MIS_NONE)
        return 1.0f;
    const struct vertex *l0 = ns == 1 ? sampled : light;
    const struct vertex *pt = nt == 1 ? sampled : &camera[nt - 1];
    const struct vertex *qs = ns == 1 ? sampled : (ns > 1 ? &light[ns - 1] : NULL);
    struct mis_rev rev = {0};
    mis_connection(s, qs, ns > 1 ? &light[ns - 2] : NULL, pt, nt > 1 ? &camera[nt - 2] : NULL, ends,
                   &rev);

    /* Walk outwards from the connection, multiplying density ratios.
     * Accumulated in double: a long glossy path can take ratios far from 1. */
    double sum = 0.0, r = 1.0;
    for (int i = nt - 1; i > 0; i--) {
        float pr = i == nt - 1 ? rev.cam_end : (i == nt - 2 ? rev.cam_before : camera[i].pdf_rev);
        r *= mis_power(b, (double)remap0(pr) / (double)remap0(camera[i].pdf_fwd));
        if ((i == nt - 1 || !camera[i].delta) && !camera[i - 1].delta)
            sum += r;
    }
    r = 1.0;
    for (int i = ns - 1; i >= 0; i--) {
        const struct vertex *v = i == 0 ? l0 : &light[i];
        float pr = i == ns - 1 ? rev.light_end : (i == ns - 2 ? rev.light_before : v->pdf_rev);
        r *= mis_power(b, (double)remap0(pr) / (double)remap0(v->pdf_fwd));
        int delta_before = i > 0 ? light[i - 1].delta : is_delta_light(s, l0);
        if ((i == ns - 1 || !v->delta) && !delta_before)
            sum += r;
    }
    return (float)(1.0 / (1.0 + sum));
}

#endif
