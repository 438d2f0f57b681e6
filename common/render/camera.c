#include "render/camera.h"

#include <math.h>

#include "base/error.h"

int mf_camera_init(struct mf_camera *cam, struct mf_v3 position, struct mf_v3 look_at,
                   struct mf_v3 up, float fov_y_deg, int width, int height)
{
    struct mf_v3 fwd = mf_v3_sub(look_at, position);
    if (!(mf_v3_length(fwd) > 0.0f))
        return MF_EINVAL;
    fwd = mf_v3_normalize(fwd);
    struct mf_v3 right = mf_v3_cross(fwd, up);
    if (!(mf_v3_length(right) > 1e-6f * mf_v3_length(up)))
        return MF_EINVAL;
    return mf_camera_init_frame(cam, position, right, up, fwd, fov_y_deg, width, height);
}

struct mf_v3 mf_camera_direction(const struct mf_camera *cam, float rx, float ry)
{
    float x = (2.0f * rx / (float)cam->width - 1.0f) * cam->tan_half_x;
    float y = (1.0f - 2.0f * ry / (float)cam->height) * cam->tan_half_y;
    return mf_v3_normalize(mf_frame_to_world(&cam->frame, mf_v3(x, y, 1.0f)));
}

int mf_camera_raster(const struct mf_camera *cam, struct mf_v3 dir, float *rx, float *ry)
{
    struct mf_v3 l = mf_frame_to_local(&cam->frame, dir);
    if (!(l.z > 0.0f))
        return 0;
    float x = l.x / (l.z * cam->tan_half_x), y = l.y / (l.z * cam->tan_half_y);
    float px = 0.5f * (x + 1.0f) * (float)cam->width;
    float py = 0.5f * (1.0f - y) * (float)cam->height;
    if (!(px >= 0.0f && px < (float)cam->width && py >= 0.0f && py < (float)cam->height))
        return 0;
    *rx = px;
    *ry = py;
    return 1;
}

int mf_camera_project(const struct mf_camera *cam, struct mf_v3 p, double *rx, double *ry)
{
    struct mf_v3 l = mf_frame_to_local(&cam->frame, mf_v3_sub(p, cam->position));
    if (!(l.z > 1e-6f * (fabsf(l.x) + fabsf(l.y))))
        return 0;
    *rx = 0.5 * ((double)l.x / ((double)l.z * (double)cam->tan_half_x) + 1.0) * cam->width;
    *ry = 0.5 * (1.0 - (double)l.y / ((double)l.z * (double)cam->tan_half_y)) * cam->height;
    return isfinite(*rx) && isfinite(*ry);
}

static float importance_of(const struct mf_camera *cam, float c)
{
    float c2 = c * c;
    return 1.0f / (cam->image_area * c2 * c2);
}

static float pdf_dir_of(const struct mf_camera *cam, float c)
{
    return 1.0f / (cam->image_area * c * c * c);
}

float mf_camera_importance(const struct mf_camera *cam, struct mf_v3 dir)
{
    float rx, ry;
    if (!mf_camera_raster(cam, dir, &rx, &ry))
        return 0.0f;
    return importance_of(cam, mf_v3_dot(dir, cam->frame.n));
}

float mf_camera_pdf_dir(const struct mf_camera *cam, struct mf_v3 dir)
{
    float rx, ry;
    if (!mf_camera_raster(cam, dir, &rx, &ry))
        return 0.0f;
    return pdf_dir_of(cam, mf_v3_dot(dir, cam->frame.n));
}

void mf_camera_on_image(const struct mf_camera *cam, struct mf_v3 dir, float *we, float *pdf_dir)
{
    float c = mf_v3_dot(dir, cam->frame.n);
    *we = importance_of(cam, c);
    *pdf_dir = pdf_dir_of(cam, c);
}

int mf_camera_set_resolution(struct mf_camera *cam, int width, int height)
{
    if (width <= 0 || height <= 0)
        return MF_EINVAL;
    cam->width = width;
    cam->height = height;
    cam->tan_half_x = cam->tan_half_y * (float)width / (float)height;
    cam->image_area = 4.0f * cam->tan_half_x * cam->tan_half_y;
    return 0;
}

int mf_camera_init_frame(struct mf_camera *cam, struct mf_v3 position, struct mf_v3 right,
                         struct mf_v3 up, struct mf_v3 forward, float fov_y_deg, int width,
                         int height)
{
    struct mf_v3 f = mf_v3_normalize(forward);
    struct mf_v3 r = mf_v3_normalize(mf_v3_sub(right, mf_v3_scale(f, mf_v3_dot(f, right))));
    struct mf_v3 u = mf_v3_sub(up, mf_v3_scale(f, mf_v3_dot(f, up)));
    u = mf_v3_normalize(mf_v3_sub(u, mf_v3_scale(r, mf_v3_dot(r, u))));
    if (!(mf_v3_length(f) > 0.5f && mf_v3_length(r) > 0.5f && mf_v3_length(u) > 0.5f) ||
        !(fov_y_deg > 0.0f && fov_y_deg < 180.0f) || width <= 0 || height <= 0)
        return MF_EINVAL;
    cam->position = position;
    cam->frame.s = r;
    cam->frame.t = u;
    cam->frame.n = f;
    cam->tan_half_y = tanf(0.5f * fov_y_deg * MF_PI / 180.0f);
    return mf_camera_set_resolution(cam, width, height);
}
