/* The floor-under-water scene of test_caustic and bench_caustic, and its
 * answer computed without the renderer's light transport (water.c). All
 * of the image is specular-diffuse-specular light when paths have depth 2
 * or 3 (camera - water - floor - water - light). */
#ifndef MF_TESTS_WATER_H
#define MF_TESTS_WATER_H

#include <stddef.h>

#include "render/camera.h"

#define RHO 0.6  /* the floor's albedo, at y = 0 */
#define IOR 1.33 /* the water's index; its surface at y = H_WATER */
#define H_WATER 0.5
#define H_LIGHT 3.0 /* the light's height, above (0, 0) */

/* The scene as JSON (res x res pixels, max depth 3): a point light of
 * intensity le (half == 0) or a downward quad light of radiance le and
 * half-side `half`. */
void water_scene_json(double half, double le, int res, char *json, size_t size);

/* The floor's irradiance at (x, 0, z). */
double water_irradiance(double x, double z, double half, double le);

/* Pixel (px, py)'s value (luminance = each channel), the mean over 2 x 2
 * positions in it, and the whole image's mean. */
double water_reference_pixel(const struct mf_camera *cam, int px, int py, double half, double le);
double water_reference_mean(const struct mf_camera *cam, double half, double le);

#endif
