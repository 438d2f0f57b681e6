/* Affine transforms as 4x4 double matrices (row-major, column vectors:
 * p' = M p). Double so that composing many steps loses nothing before
 * the result is rounded to float geometry. */
#ifndef MF_RENDER_TRANSFORM_H
#define MF_RENDER_TRANSFORM_H

#include "base/v3.h"

struct mf_transform {
    double m[4][4];
};

struct mf_transform mf_transform_identity(void);
struct mf_transform mf_transform_translate(double x, double y, double z);
struct mf_transform mf_transform_scale(double x, double y, double z);
/* Rotation by angle_deg about axis (need not be unit; must be non-zero). */
struct mf_transform mf_transform_rotate(double angle_deg, struct mf_v3 axis);
/* a * b: apply b first, then a. */
struct mf_transform mf_transform_mul(const struct mf_transform *a, const struct mf_transform *b);

struct mf_v3 mf_transform_point(const struct mf_transform *t, struct mf_v3 p);
struct mf_v3 mf_transform_vector(const struct mf_transform *t, struct mf_v3 v);

/* The inverse of t; returns 0 (out untouched) when t is singular. */
int mf_transform_inverse(const struct mf_transform *t, struct mf_transform *out);

/* Returns 1 if every entry is finite and the last row is (0, 0, 0, 1). */
int mf_transform_is_affine(const struct mf_transform *t);

/* If the linear part is a rotation times a uniform scale s > 0 (within a
 * relative 1e-4), stores s and returns 1; otherwise returns 0. */
int mf_transform_uniform_scale(const struct mf_transform *t, double *s);

/* The images of the unit axes under t's linear part, as an orthonormal
 * frame (s, t, n = x, y, z; mirrored if t mirrors), for a light's own
 * space. Returns 0 unless the linear part is a rotation (possibly mirrored)
 * times a uniform scale, so that directions map without distortion. */
int mf_transform_frame(const struct mf_transform *t, struct mf_frame *out);

#endif
