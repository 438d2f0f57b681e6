/* What scattering at a hit sees: the material with its textures looked up
 * at the hit's (u, v), and the shading frame (interpolated normals, bump
 * mapping). Pure functions of the scene and the hit, so a path's
 * contribution stays a deterministic function of its primary samples. */
#ifndef MF_RENDER_SURFACE_H
#define MF_RENDER_SURFACE_H

#include "render/bvh.h"

/* The material at a hit (mf_surface_material below). Untextured
 * materials come back as the scene's own (no copy); textured ones are
 * evaluated into *scratch, which the returned pointer then points at. */
const struct mf_material *mf_surface_material_textured(const struct mf_scene *scene,
                                                       const struct mf_hit *hit,
                                                       struct mf_material *scratch);

/* The shading frame at a hit (mf_surface_frame below): z is the shading
 * normal, bumped when the hit's material has a displacement texture, on
 * the side of the hit's shading normal. */
struct mf_frame mf_surface_frame_bumped(const struct mf_scene *scene, const struct mf_hit *hit);

/* mf_surface_material and mf_surface_frame decide inline, since every
 * hit of a path asks: an untextured material and an unbumped frame take
 * no call. */
static inline const struct mf_material *mf_surface_material(const struct mf_scene *scene,
                                                            const struct mf_hit *hit,
                                                            struct mf_material *scratch)
{
    const struct mf_material *src = &scene->materials[hit->material];
    return src->textured ? mf_surface_material_textured(scene, hit, scratch) : src;
}

static inline struct mf_frame mf_surface_frame(const struct mf_scene *scene,
                                               const struct mf_hit *hit)
{
    const struct mf_material *m = &scene->materials[hit->material];
    if (m->textured && m->tex[MF_SLOT_BUMP] >= 0)
        return mf_surface_frame_bumped(scene, hit);
    return mf_frame_from_normal(hit->ns);
}

/* The factor that makes scattering with shading normals reciprocal for
 * light carried from the lights (Veach's thesis, section 5.3):
 * |wo.ns| |wi.ng| / (|wo.ng| |wi.ns|) for importance, 1 for radiance; wo
 * and wi are world directions away from the surface, ns the shading and ng
 * the geometric normal. 0 where wo grazes the geometric surface. */
float mf_surface_adjoint(struct mf_v3 wo, struct mf_v3 wi, struct mf_v3 ns, struct mf_v3 ng);

#endif
