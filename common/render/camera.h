/* Pinhole perspective camera. Raster coordinates run from (0, 0) at the
 * top-left corner of the image to (width, height); pixel (x, y) covers
 * [x, x+1) x [y, y+1).
 *
 * Importance is normalized so that a pixel's value is the average radiance
 * arriving through it: We = 1 / (A cos^4 theta), where A is the area of the
 * image rectangle on the plane at unit distance in front of the pinhole. */
#ifndef MF_RENDER_CAMERA_H
#define MF_RENDER_CAMERA_H

#include "base/v3.h"

struct mf_camera {
    struct mf_v3 position;
    struct mf_frame frame; /* s: right, t: up, n: forward */
    float tan_half_x, tan_half_y;
    float image_area; /* A above */
    int width, height;
};

/* fov_y_deg is the full vertical field of view. Fails with MF_EINVAL for a
 * degenerate set-up (look_at == position, up parallel to the view, fov
 * outside (0, 180), a non-positive resolution). */
int mf_camera_init(struct mf_camera *cam, struct mf_v3 position, struct mf_v3 look_at,
                   struct mf_v3 up, float fov_y_deg, int width, int height);

/* The same from an explicit frame: image right, image up and the view
 * direction (made orthonormal here, keeping right's side, so a mirrored
 * frame stays mirrored). */
int mf_camera_init_frame(struct mf_camera *cam, struct mf_v3 position, struct mf_v3 right,
                         struct mf_v3 up, struct mf_v3 forward, float fov_y_deg, int width,
                         int height);

/* Changes the resolution, keeping the vertical field of view. */
int mf_camera_set_resolution(struct mf_camera *cam, int width, int height);

/* The unit direction through raster point (rx, ry). */
struct mf_v3 mf_camera_direction(const struct mf_camera *cam, float rx, float ry);

/* Projects a direction leaving the pinhole onto the raster. Returns 0 when
 * it misses the image (behind the camera or outside the frame). */
int mf_camera_raster(const struct mf_camera *cam, struct mf_v3 dir, float *rx, float *ry);

/* The raster position of a point, not clipped to the frame, in double
 * precision. Returns 0 when the point is behind the pinhole or so close to
 * its plane that the position would be meaningless. */
int mf_camera_project(const struct mf_camera *cam, struct mf_v3 p, double *rx, double *ry);

/* We for a unit direction leaving the pinhole (0 outside the frame). */
float mf_camera_importance(const struct mf_camera *cam, struct mf_v3 dir);

/* Solid-angle density of mf_camera_direction() at a uniformly chosen raster
 * point: 1 / (A cos^3 theta); 0 outside the frame. */
float mf_camera_pdf_dir(const struct mf_camera *cam, struct mf_v3 dir);

/* Both of the above for a unit direction that mf_camera_raster() has put
 * on the image (the same values, without projecting it again). */
void mf_camera_on_image(const struct mf_camera *cam, struct mf_v3 dir, float *we, float *pdf_dir);

#endif
