#include "engine/plan.h"

#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <string.h>

#include "engine/engine.h"
#include "render/bsdf.h"

static int triangle_in_frame(const struct mf_scene *s, const struct mf_light *l)
{
    const struct mf_camera *cam = &s->camera;
    const uint32_t *tri = s->indices + 3 * (size_t)l->prim;
    struct mf_v3 a = s->positions[tri[0]], b = s->positions[tri[1]], c = s->positions[tri[2]];
    /* One-sided emitters give nothing to a pinhole behind their plane (the
     * light's normal is the winding's, as in light.c). */
    struct mf_v3 n = mf_v3_cross(mf_v3_sub(b, a), mf_v3_sub(c, a));
    if (!l->two_sided && !(mf_v3_dot(n, mf_v3_sub(cam->position, a)) > 0.0f))
        return 0;
    double x[3], y[3];
    const struct mf_v3 v[3] = {a, b, c};
    for (int k = 0; k < 3; k++)
        if (!mf_camera_project(cam, v[k], &x[k], &y[k]))
            return 1; /* reaches behind the pinhole's plane: assume seen */
    double x0 = fmin(fmin(x[0], x[1]), x[2]), x1 = fmax(fmax(x[0], x[1]), x[2]);
    double y0 = fmin(fmin(y[0], y[1]), y[2]), y1 = fmax(fmax(y[0], y[1]), y[2]);
    return x1 >= 0.0 && y1 >= 0.0 && x0 <= cam->width && y0 <= cam->height;
}

static int sphere_in_frame(const struct mf_scene *s, const struct mf_light *l)
{
    const struct mf_sphere *sp = &s->spheres[l->prim];
    struct mf_v3 d = mf_v3_sub(sp->center, s->camera.position);
    /* Conservative: in frame unless wholly behind the pinhole's plane. */
    return mf_v3_dot(d, s->camera.frame.n) > -sp->radius;
}

int mf_plan_emitter_in_frame(const struct mf_scene *scene)
{
    for (size_t i = 0; i < scene->light_count; i++) {
        const struct mf_light *l = &scene->lights[i];
        if (mf_rgb_is_black(l->radiance))
            continue;
        /* An environment is behind everything: wherever the geometry leaves
         * a gap, a camera ray sees it (conservative: occlusion aside). */
        if (l->type == MF_LIGHT_INFINITE)
            return 1;
        if ((l->type == MF_LIGHT_TRIANGLE && triangle_in_frame(scene, l)) ||
            (l->type == MF_LIGHT_SPHERE && sphere_in_frame(scene, l)))
            return 1;
    }
    return 0;
}

static void add(struct mf_plan *p, const char *name, int used, const char *fmt, ...)
    __attribute__((format(printf, 4, 5)));

static void add(struct mf_plan *p, const char *name, int used, const char *fmt, ...)
{
    if (p->count >= MF_PLAN_ITEMS)
        return;
    struct mf_plan_item *it = &p->item[p->count++];
    it->name = name;
    it->used = used;
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(it->why, sizeof(it->why), fmt, ap);
    va_end(ap);
}

void mf_plan_make(const struct mf_scene *scene, const struct mf_engine_options *opt,
                  struct mf_plan *plan)
{
    memset(plan, 0, sizeof(*plan));
    const char *keep = opt->keep_all ? " (kept: --keep-all)" : "";

    if (!opt->separate_emitters && !opt->separate_direct) {
        add(plan, "separate pass", 0, "the chains carry emitters seen directly");
    } else if (opt->separate_direct || opt->keep_all || mf_plan_emitter_in_frame(scene)) {
        plan->separate_pass = 1;
        add(plan, "separate pass", 1, "%s%s",
            opt->separate_direct   ? "emitters seen directly and direct light"
            : scene->env_count > 0 ? "an environment light: camera rays that leave the scene see it"
                                   : "an emitter faces the camera inside the frame",
            opt->separate_direct ? "" : keep);
    } else {
        add(plan, "separate pass", 0,
            "no emitter faces the camera inside the frame: no camera ray can hit one");
    }

    plan->lean_pool = !opt->keep_all && opt->pool.size == 0;
    if (opt->pool.size)
        add(plan, "pool samples past the se(b*) target", 1, "pool size set to %zu per class",
            opt->pool.size);
    else if (plan->lean_pool)
        add(plan, "pool samples past the se(b*) target", 0,
            "sized from a pilot of %zu per class for se(b*)/b* = %.3g (a third of the target "
            "error if smaller), no floor above that; with a time budget cut to fit half of it, "
            "and doubled while it fits in 3 %%",
            opt->pool.pilot, opt->pool.rel_error);
    else
        add(plan, "pool samples past the se(b*) target", 1,
            "a pilot of 8192 per class and at least 50000 samples%s", keep);

    int area = mf_scene_has_area_light(scene), env = scene->env_count > 0;
    if (area || env || opt->keep_all)
        add(plan, "BDPT s = 0 (camera paths that hit an emitter)", 1, "%s%s",
            env ? (area ? "area lights, and an environment that escaping camera paths collect"
                        : "an environment light: camera paths that escape collect it")
                : (area ? "the scene has area lights" : "only point and distant lights"),
            area || env ? "" : keep);
    else
        add(plan, "BDPT s = 0 (camera paths that hit an emitter)", 0,
            "only point and distant lights: no camera path can hit an emitter");
    add(plan, "BDPT t = 0 (light paths that hit the lens)", 0,
        "a pinhole camera cannot be hit (never implemented)");

    if (scene->light_count == 1)
        add(plan, "light selection", 0, "one light: chosen without a search");
    else
        add(plan, "light selection", 1, "by emitted power over %zu lights", scene->light_count);

    size_t delta = 0;
    for (size_t i = 0; i < scene->material_count; i++)
        delta += mf_bsdf_is_delta(&scene->materials[i]) != 0;
    if (delta)
        add(plan, "specular (delta) vertices", 1, "%zu perfectly smooth material%s", delta,
            delta == 1 ? "" : "s");
    else
        add(plan, "specular (delta) vertices", 0,
            "no perfectly smooth surface: the delta branches are never taken");

    add(plan, "per-pixel error layer", 1,
        "the image's error bar (EXR layer stderr); computed once, at the end");
    size_t textured = 0;
    for (size_t i = 0; i < scene->material_count; i++)
        textured += scene->materials[i].textured != 0;
    if (textured)
        add(plan, "textures", 1, "%zu textured material%s, %zu image%s", textured,
            textured == 1 ? "" : "s", scene->image_count, scene->image_count == 1 ? "" : "s");
    else
        add(plan, "textures", 0, "no material is textured: lookups are never made");
}

void mf_plan_note_missing(struct mf_plan *plan, const char *sentence)
{
    if (sentence[0])
        add(plan, "specular-diffuse-specular light", 0, "%s", sentence);
}

void mf_plan_note_caustics(struct mf_plan *plan, int used, int found)
{
    if (used)
        add(plan, "caustic pass", 1,
            found ? "progressive photon mapping carries the light seen and lit through smooth "
                    "surfaces (specular-diffuse-specular), which the chains leave to it"
                  : "asked for: progressive photon mapping carries the light seen and lit "
                    "through smooth surfaces, which the chains leave to it");
    else
        add(plan, "caustic pass", 0,
            found ? "turned off: the specular-diffuse-specular light above is missing"
                  : "no surface seen and lit only through smooth surfaces");
}
