/* A diffuse floor under a flat water surface, lit from above, seen
 * through the water: the scene and its independently computed answer
 * (see tests/integration/test_caustic.c for the derivation), shared by
 * test_caustic and bench/bench_caustic.c. Pure arithmetic: Snell's law,
 * Fresnel transmittance and the flux-tube area ratio of a point source
 * seen through a flat interface, integrated over the light; nothing of the
 * renderer's light transport. */
#include "water.h"

#include <math.h>
#include <stdio.h>
#include <string.h>

/* Unpolarized Fresnel transmittance through an interface of relative
 * index n, from the air side at cos_i (the same from the other side at
 * the refracted angle). */
static double transmit(double cos_i, double n)
{
    double sin2 = (1.0 - cos_i * cos_i) / (n * n);
    double cos_t = sqrt(1.0 - sin2);
    double rs = (cos_i - n * cos_t) / (cos_i + n * cos_t);
    double rp = (n * cos_i - cos_t) / (n * cos_i + cos_t);
    return 1.0 - 0.5 * (rs * rs + rp * rp);
}

/* Horizontal distance travelled from the light to the floor by a ray
 * leaving the light at angle ta from the vertical, and its derivative. */
static double reach(double ta, double *d_reach)
{
    double tw = asin(sin(ta) / IOR), up = H_LIGHT - H_WATER;
    double dtw = cos(ta) / (IOR * cos(tw));
    *d_reach = up / (cos(ta) * cos(ta)) + H_WATER / (cos(tw) * cos(tw)) * dtw;
    return up * tan(ta) + H_WATER * tan(tw);
}

/* Irradiance at the floor at horizontal distance r from a point source of
 * intensity cos(ta)^power per steradian towards angle ta: flux into the cone
 * sin(ta) dta dphi lands on the ring r dr dphi. */
static double irradiance_point(double r, double intensity_cos_power)
{
    /* Newton's method from the paraxial guess: reach() is increasing and
     * convex in ta, so the iterates approach the root from above. */
    double d, ta = atan(r / (H_LIGHT - H_WATER + H_WATER / IOR));
    for (int it = 0; it < 12; it++) {
        double step = (reach(ta, &d) - r) / d;
        ta = fmin(fmax(ta - step, 0.0), 1.5707);
        if (fabs(step) < 1e-13)
            break;
    }
    reach(ta, &d);
    double emit = pow(cos(ta), intensity_cos_power), t = transmit(cos(ta), IOR);
    if (r < 1e-9)
        return emit * t / (d * d);
    return emit * t * sin(ta) / (r * d);
}

/* Irradiance at floor point (x, z): a point light of intensity le at
 * (0, H_LIGHT, 0) for half == 0, else a downward one-sided quad of
 * radiance le and half-side `half` (midpoint rule). */
double water_irradiance(double x, double z, double half, double le)
{
    if (half == 0.0)
        return le * irradiance_point(hypot(x, z), 0.0);
    /* Midpoint rule: the integrand varies on the scale of the light's
     * height, so a light much smaller than that needs few points. */
    int q = half <= 0.25 ? 8 : 32;
    double h = 2.0 * half / q, sum = 0.0;
    for (int i = 0; i < q; i++)
        for (int j = 0; j < q; j++) {
            double lx = -half + (i + 0.5) * h, lz = -half + (j + 0.5) * h;
            sum += irradiance_point(hypot(x - lx, z - lz), 1.0);
        }
    return le * sum * h * h;
}

double water_reference_pixel(const struct mf_camera *cam, int px, int py, double half, double le)
{
    double sum = 0.0;
    for (int k = 0; k < 4; k++) {
        float rx = (float)px + ((float)(k % 2) + 0.5f) / 2.0f;
        float ry = (float)py + ((float)(k / 2) + 0.5f) / 2.0f;
        struct mf_v3 d = mf_v3_normalize(mf_camera_direction(cam, rx, ry));
        struct mf_v3 o = cam->position;
        double t = (H_WATER - (double)o.y) / (double)d.y;
        double wx = (double)o.x + t * (double)d.x, wz = (double)o.z + t * (double)d.z;
        double cos_i = -(double)d.y, sin_i = sqrt(1.0 - cos_i * cos_i);
        double sin_t = sin_i / IOR, tan_t = sin_t / sqrt(1.0 - sin_t * sin_t);
        double hl = hypot((double)d.x, (double)d.z);
        double fx = wx + H_WATER * tan_t * (double)d.x / hl;
        double fz = wz + H_WATER * tan_t * (double)d.z / hl;
        sum += transmit(cos_i, IOR) / (IOR * IOR) * RHO / M_PI * water_irradiance(fx, fz, half, le);
    }
    return sum / 4.0;
}

double water_reference_mean(const struct mf_camera *cam, double half, double le)
{
    double sum = 0.0;
    for (int py = 0; py < cam->height; py++)
        for (int px = 0; px < cam->width; px++)
            sum += water_reference_pixel(cam, px, py, half, le);
    return sum / ((double)cam->width * (double)cam->height);
}

void water_scene_json(double half, double le, int res, char *json, size_t size)
{
    char light[512];
    if (half == 0.0)
        snprintf(light, sizeof(light),
                 "\"lights\": [{\"type\": \"point\", \"position\": [0, %g, 0],"
                 " \"intensity\": [%g, %g, %g]}],",
                 H_LIGHT, le, le, le);
    snprintf(json, size,
             "{\"camera\": {\"position\": [0, 2.4, -2.6], \"look_at\": [0, 0, 0],"
             " \"fov\": 30, \"resolution\": [%d, %d]},"
             " \"integrator\": {\"max_depth\": 3, \"rr_depth\": 64},"
             " \"materials\": {\"sand\": {\"type\": \"diffuse\", \"albedo\": %g},"
             "  \"water\": {\"type\": \"dielectric\", \"ior\": %g},"
             "  \"black\": {\"type\": \"diffuse\", \"albedo\": 0}},"
             " %s"
             " \"shapes\": ["
             "  {\"type\": \"quad\", \"material\": \"sand\","
             "   \"vertices\": [[-4, 0, -4], [-4, 0, 4], [4, 0, 4], [4, 0, -4]]},"
             "  {\"type\": \"quad\", \"material\": \"water\","
             "   \"vertices\": [[-4, %g, -4], [-4, %g, 4], [4, %g, 4], [4, %g, -4]]}]}",
             res, res, RHO, IOR, half == 0.0 ? light : "", H_WATER, H_WATER, H_WATER, H_WATER);
    if (half > 0.0) {
        /* The area light: a quad facing down. */
        char *end = json + strlen(json) - 2; /* before "]}" */
        snprintf(end, size - (size_t)(end - json),
                 ", {\"type\": \"quad\", \"material\": \"black\","
                 " \"emission\": [%g, %g, %g],"
                 " \"vertices\": [[%g, %g, %g], [%g, %g, %g], [%g, %g, %g], [%g, %g, %g]]}]}",
                 le, le, le, -half, H_LIGHT, -half, half, H_LIGHT, -half, half, H_LIGHT, half,
                 -half, H_LIGHT, half);
    }
}
