/* What scattering at a hit sees: the material with its textures looked up
 * at the hit's (u, v), and the shading frame (interpolated normals, bump
 * mapping). Pure functions of the scene and the hit, so a path's
 * contribution stays a deterministic function of its primary samples. */
#ifndef MF_RENDER_SURFACE_H
#define MF_RENDER_SURFACE_H

#include "render/bvh.h"

/* The material at a hit. Untextured materials come back as the scene's
 * own (no copy); textured ones are evaluated into *scratch, which the
 * returned pointer then points at. */
const struct mf_material *mf_surface_material(const struct mf_scene *scene,
                                              const struct mf_hit *hit,
                                              struct mf_material *scratch);

/* The shading frame at a hit: z is the shading normal, bumped when the
 * hit's material has a displacement texture, on the side of the hit's
 * shading normal. */
struct mf_frame mf_surface_frame(const struct mf_scene *scene, const struct mf_hit *hit);

/* The factor that makes scattering with shading normals reciprocal for
 * light carried from the lights (Veach's thesis, section 5.3):
 * |wo.ns| |wi.ng| / (|wo.ng| |wi.ns|) for importance, 1 for radiance; wo
 * and wi are world directions away from the surface, ns the shading and ng
 * the geometric normal. 0 where wo grazes the geometric surface. */
float mf_surface_adjoint(struct mf_v3 wo, struct mf_v3 wi, struct mf_v3 ns, struct mf_v3 ng);

#endif
