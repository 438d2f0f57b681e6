#include "engine/plan.h"

#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <string.h>

#include "engine/engine.h"
#include "render/bsdf.h"
#include "render/caustic.h"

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

void mf_plan_note_tail(struct mf_plan *plan, int from, int to, double pilot_share,
                       double budget_share, double spp, double mean, double se, double seconds,
                       uint64_t samples)
{
    char budget[64] = "";
    if (budget_share > 0.0)
        snprintf(budget, sizeof(budget), ", %.0f %% of the time budget", 100.0 * budget_share);
    add(plan, "tail pass", 1,
        "depths %d to %d are path traced (%.3g samples a pixel, %llu in all, %.2f s%s; mean "
        "luminance %.4g +- %.2g) instead of by chains: the pool's pilot expected each of "
        "them to rest on fewer than 10 effective samples, too few for its b* (they held "
        "%.2g %% of the pilot's light)",
        from, to, spp, (unsigned long long)samples, seconds, budget, mean, se, 100.0 * pilot_share);
}

void mf_plan_note_caustics(struct mf_plan *plan, int used, enum mf_sds_finding found)
{
    if (used)
        add(plan, "caustic pass", 1,
            found == MF_SDS_FOUND_ONLY
                ? "progressive photon mapping carries the light seen and lit through smooth "
                  "surfaces (specular-diffuse-specular), which the chains leave to it"
                : "asked for: progressive photon mapping carries the light seen and lit "
                  "through smooth surfaces, which the chains leave to it");
    else if (found == MF_SDS_FOUND_PARTIAL)
        add(plan, "caustic pass", 0,
            "not run: --caustics auto runs it only for surfaces lit only through smooth "
            "surfaces (on runs it for any); the part of the light above that comes by way of "
            "smooth surfaces is missing");
    else
        add(plan, "caustic pass", 0,
            found == MF_SDS_FOUND_ONLY
                ? "turned off: the specular-diffuse-specular light above is missing"
                : "no surface seen and lit only through smooth surfaces");
}

void mf_plan_note_caustics_left_out(struct mf_plan *plan, double camera, double share)
{
    add(plan, "caustic pass", 0,
        "left out: one round's camera rays would take %.3g s (measured), more than the pass's "
        "share of the time budget (%.3g s); the specular-diffuse-specular light above is missing",
        camera, share);
}

/* The photons depend on the measured costs (clock readings) and the
 * budget alone, never on the pass's image or its error estimates: a size
 * or a stop chosen from the estimate it is making would make the number
 * of iterations averaged depend on their own noise, and so bias the
 * average. */
void mf_plan_caustic_photons(double camera, double photon, double setup, double seconds,
                             uint64_t most, int max_iterations, struct mf_plan_caustic *out)
{
    double n0 = (double)most, n = n0;
    double fit = photon > 0.0 ? (MF_PLAN_ROUND_PART * seconds - camera) / photon : n0;
    double least = photon > 0.0 ? fmin(fmax(camera / photon, MF_PLAN_MIN_PHOTONS), n0) : n0;
    if (fit >= n0) {
        out->why = MF_PLAN_PHOTONS_FIT;
    } else if (least >= n0) {
        out->why = MF_PLAN_PHOTONS_KEPT;
    } else {
        /* Whole photons: down to fit, up to the floor (the floor wins). */
        n = fit > least ? fmax(floor(fit), ceil(least)) : ceil(least);
        out->why = fit > least ? MF_PLAN_PHOTONS_CUT : MF_PLAN_PHOTONS_FLOOR;
    }
    out->photons = n >= 1.0 ? (uint64_t)n : 1;
    out->round = camera + photon * (double)out->photons;
    /* The pass starts rounds until its time is up, so it does the first
     * round that reaches it; the first also pays the set-up. */
    double k = out->round > 0.0 ? ceil((seconds - setup) / out->round) : (double)max_iterations;
    out->iterations = k < 1.0 ? 1 : k > max_iterations ? max_iterations : (int)k;
}

static const char *photons_why(enum mf_plan_photons why)
{
    switch (why) {
    case MF_PLAN_PHOTONS_FIT:
        return "all kept: a round fits in a fifth of the pass's time";
    case MF_PLAN_PHOTONS_KEPT:
        return "all kept: they cost no more than the camera side, so cutting them would save "
               "little time and cost the estimate its density";
    case MF_PLAN_PHOTONS_CUT:
        return "cut until a round fits in a fifth of the pass's time";
    default:
        return "cut only to where they cost what the camera side does: a round is still longer "
               "than a fifth of the pass's time";
    }
}

void mf_plan_note_caustic_size(struct mf_plan *plan, const struct mf_caustic_cost *cost,
                               const struct mf_plan_caustic *pc, double seconds, uint64_t most)
{
    add(plan, "caustic pass size", 1,
        "a measured round (%llu camera rays, %llu photons, %.3g s of CPU at %.2f of a core) "
        "puts one at %.3g s: camera side %.3g s, photons %.3g s (the first round %.3g s more); "
        "%llu photons per group (of %llu), %s; about %d rounds in %.3g s",
        (unsigned long long)cost->rays, (unsigned long long)cost->photons, cost->cpu, cost->share,
        pc->round, cost->camera, cost->photon * (double)pc->photons, cost->setup,
        (unsigned long long)pc->photons, (unsigned long long)most, photons_why(pc->why),
        pc->iterations, seconds);
}
