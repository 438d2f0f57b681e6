/* pbrt-v4 light sources: LightSource point, distant and infinite. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "base/array.h"
#include "base/error.h"
#include "base/log.h"
#include "render/envmap.h"
#include "render/pbrt_parse.h"

/* Refuses what pbrt-v4 does not define for a light at infinity. */
static int refuse_power(struct mf_pbrt_parser *p, struct mf_pbrt_params *ps, const char *type,
                        int line)
{
    if (mf_pbrt_find(ps, "power"))
        return mf_pbrt_fail(p, line,
                            "LightSource \"%s\": pbrt-v4 defines no \"power\" for it; give "
                            "\"illuminance\" or \"scale\"",
                            type);
    return 0;
}

/* pbrt-v4's point light: intensity I times scale, or, given "power" P,
 * I scale P / (4 pi). */
static int light_point(struct mf_pbrt_parser *p, struct mf_pbrt_params *ps, int line)
{
    struct mf_rgb in = mf_rgb(1, 1, 1);
    double scale = 1.0, power = -1.0, from[3] = {0, 0, 0};
    int rc = 0;
    struct mf_pbrt_param *f = mf_pbrt_find(ps, "from");
    if (f && f->count == 3)
        memcpy(from, f->nums, sizeof(from));
    else if (f)
        return mf_pbrt_fail(p, line, "LightSource \"point\": \"point3 from\" needs three numbers");
    if ((rc = mf_pbrt_rgb(p, ps, "I", &in)) < 0 ||
        (rc = mf_pbrt_float(p, ps, "scale", &scale)) < 0 ||
        (rc = mf_pbrt_float(p, ps, "power", &power)) < 0)
        return rc;
    if (power > 0.0)
        scale *= power / (4.0 * M_PI);
    struct mf_v3 at =
        mf_transform_point(&p->gs.ctm, mf_v3((float)from[0], (float)from[1], (float)from[2]));
    return mf_scene_add_point_light(p->scene, at, mf_rgb_scale(in, (float)scale));
}

/* pbrt-v4's distant light: light arriving along from - to (in light
 * space), L times scale; "illuminance" E multiplies the scale by E, so that
 * a surface facing the light receives E. */
static int light_distant(struct mf_pbrt_parser *p, struct mf_pbrt_params *ps, int line)
{
    struct mf_rgb l = mf_rgb(1, 1, 1);
    double scale = 1.0, e = -1.0, from[3] = {0, 0, 0}, to[3] = {0, 0, 1};
    int rc = refuse_power(p, ps, "distant", line);
    struct mf_pbrt_param *f = mf_pbrt_find(ps, "from"), *t = mf_pbrt_find(ps, "to");
    if (rc == 0 && ((f && f->count != 3) || (t && t->count != 3)))
        rc = mf_pbrt_fail(p, line,
                          "LightSource \"distant\": \"from\" and \"to\" need three numbers");
    if (rc < 0 || (rc = mf_pbrt_rgb(p, ps, "L", &l)) < 0 ||
        (rc = mf_pbrt_float(p, ps, "scale", &scale)) < 0 ||
        (rc = mf_pbrt_float(p, ps, "illuminance", &e)) < 0)
        return rc;
    if (f)
        memcpy(from, f->nums, sizeof(from));
    if (t)
        memcpy(to, t->nums, sizeof(to));
    if (e > 0.0)
        scale *= e;
    struct mf_v3 w =
        mf_transform_vector(&p->gs.ctm, mf_v3((float)(from[0] - to[0]), (float)(from[1] - to[1]),
                                              (float)(from[2] - to[2])));
    if (!(mf_v3_length(w) > 0.0f) || !mf_v3_is_finite(w))
        return mf_pbrt_fail(p, line, "LightSource \"distant\": \"from\" and \"to\" coincide");
    if (!(l.r >= 0 && l.g >= 0 && l.b >= 0 && scale >= 0))
        return mf_pbrt_fail(p, line, "LightSource \"distant\": L must not be negative");
    return mf_scene_add_distant_light(p->scene, w, mf_rgb_scale(l, (float)scale));
}

/* An environment image: *map, or (every pixel the same) *map NULL and *l
 * that value. */
static int read_envmap(struct mf_pbrt_parser *p, struct mf_pbrt_param *file, int line,
                       struct mf_envmap **map, struct mf_rgb *l)
{
    if (file->nstr != 1)
        return mf_pbrt_fail(p, line,
                            "LightSource \"infinite\": \"string filename\" needs one name");
    char full[4096], why[700];
    if (mf_pbrt_resolve(p, file->strs[0], full, sizeof(full)) < 0)
        return mf_pbrt_fail(p, line,
                            "LightSource \"infinite\": image \"%.300s\" is not one of the "
                            "scene's files",
                            file->strs[0]);
    char where[4400];
    snprintf(where, sizeof(where), "%s:%d", p->file, line);
    int rc = mf_envmap_read_for_scene(p->scene, full, where, map, l, why, sizeof(why));
    if (rc == MF_ENOMEM)
        return rc;
    if (rc < 0)
        return mf_pbrt_fail(p, line, "LightSource \"infinite\": %s", why);
    return 0;
}

/* pbrt-v4's infinite light: constant L, or an image in the equal-area
 * square parameterisation, in the light's space (+z up) under the CTM;
 * "illuminance" E scales it so that an upward-facing (+z) patch receives
 * E: E / pi for a constant light. */
static int light_infinite(struct mf_pbrt_parser *p, struct mf_pbrt_params *ps, int line)
{
    struct mf_rgb l = mf_rgb(1, 1, 1);
    double scale = 1.0, e = -1.0;
    struct mf_frame frame;
    int rc = refuse_power(p, ps, "infinite", line);
    if (rc == 0 && mf_pbrt_find(ps, "portal"))
        rc = mf_pbrt_fail(p, line, "LightSource \"infinite\": portals are not supported yet");
    if (rc == 0 && mf_pbrt_find(ps, "filename") && mf_pbrt_find(ps, "L"))
        rc =
            mf_pbrt_fail(p, line, "LightSource \"infinite\": give \"L\" or \"filename\", not both");
    if (rc < 0 || (rc = mf_pbrt_rgb(p, ps, "L", &l)) < 0 ||
        (rc = mf_pbrt_float(p, ps, "scale", &scale)) < 0 ||
        (rc = mf_pbrt_float(p, ps, "illuminance", &e)) < 0)
        return rc;
    if (!mf_transform_frame(&p->gs.ctm, &frame))
        return mf_pbrt_fail(p, line,
                            "LightSource \"infinite\": the transform must be a rotation (and a "
                            "uniform scale)");
    if (!(l.r >= 0 && l.g >= 0 && l.b >= 0 && scale >= 0))
        return mf_pbrt_fail(p, line, "LightSource \"infinite\": L must not be negative");
    struct mf_envmap *map = NULL;
    struct mf_pbrt_param *file = mf_pbrt_find(ps, "filename");
    if (file && (rc = read_envmap(p, file, line, &map, &l)) < 0)
        return rc;
    if (e > 0.0) {
        /* An upward-facing patch receives pi L from a constant light. */
        double upper = map ? mf_envmap_upper_irradiance(map) : M_PI * (double)mf_rgb_luminance(l);
        if (upper > 0.0)
            scale *= e / upper;
    }
    rc = mf_scene_add_infinite_light(p->scene, mf_rgb_scale(l, (float)scale), &frame, map);
    if (rc == MF_EINVAL)
        return mf_pbrt_fail(p, line, "LightSource \"infinite\": at most %d environment lights",
                            MF_SCENE_MAX_ENV);
    return rc;
}

int mf_pbrt_light(struct mf_pbrt_parser *p, int line)
{
    char type[64];
    struct mf_pbrt_params ps;
    int rc = mf_pbrt_read_typed(p, "LightSource", type, sizeof(type), &ps);
    if (rc < 0)
        return rc;
    if (strcmp(type, "point") == 0)
        rc = light_point(p, &ps, line);
    else if (strcmp(type, "distant") == 0)
        rc = light_distant(p, &ps, line);
    else if (strcmp(type, "infinite") == 0)
        rc = light_infinite(p, &ps, line);
    else
        rc = mf_pbrt_fail(p, line,
                          "LightSource \"%s\" is not supported (\"point\", \"distant\" and "
                          "\"infinite\" are)",
                          type);
    if (rc == 0)
        mf_pbrt_warn_unused(p, &ps, "LightSource");
    mf_pbrt_params_free(&ps);
    return rc;
}
