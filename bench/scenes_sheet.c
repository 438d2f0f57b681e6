/* bench_scenes: the contact sheet and the PLY timings (see scenes.h). */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "base/clock.h"
#include "base/error.h"
#include "image/exr.h"
#include "image/png.h"
#include "render/ply.h"
#include "scenes.h"

#define SHEET_COLS 4

#define SHEET_GAP 4

/* Copies a w x h image into the sheet at (x0, y0), centred in a cell
 * `cell` pixels wide. */
static void blit(float *sheet, int sheet_w, const float *img, int w, int h, int x0, int y0,
                 int cell)
{
    x0 += (cell - w) / 2;
    for (int y = 0; y < h; y++)
        memcpy(sheet + 3 * ((size_t)(y0 + y) * sheet_w + x0), img + 3 * (size_t)y * w,
               3 * (size_t)w * sizeof(float));
}

static float *read_cell(const char *out, const char *scene, const char *what, int *w, int *h)
{
    char path[4096], err[1024];
    snprintf(path, sizeof(path), "%s/%s/%s.exr", out, scene, what);
    float *rgb = NULL;
    if (access(path, R_OK) != 0) /* not rendered: quietly a placeholder */
        return NULL;
    if (mf_exr_read(path, "", w, h, &rgb, err, sizeof(err)) < 0)
        return NULL;
    return rgb;
}

/* One row per scene: PT | BDPT | MMLT | reference; rows as tall as the
 * scene's reference at its reduced size. */
int scenes_sheet_main(const char *png, const char *out, char **scenes, int count, int cell)
{
    const char *what[SHEET_COLS] = {"pt", "bdpt", "mmlt", "ref"};
    int sheet_w = SHEET_COLS * cell + (SHEET_COLS + 1) * SHEET_GAP, sheet_h = SHEET_GAP;
    int *heights = calloc((size_t)count, sizeof(int));
    if (heights == NULL)
        return 1;
    for (int i = 0; i < count; i++) {
        int w, h;
        float *ref = read_cell(out, scenes[i], "ref", &w, &h);
        heights[i] = ref ? h : cell / 2;
        sheet_h += heights[i] + SHEET_GAP;
        free(ref);
    }
    float *sheet = malloc(3 * (size_t)sheet_w * sheet_h * sizeof(float));
    if (sheet == NULL)
        return 1;
    for (size_t p = 0; p < 3 * (size_t)sheet_w * sheet_h; p++)
        sheet[p] = 0.02f;
    int y0 = SHEET_GAP;
    for (int i = 0; i < count; i++) {
        for (int c = 0; c < SHEET_COLS; c++) {
            int x0 = SHEET_GAP + c * (cell + SHEET_GAP), w, h;
            float *img = read_cell(out, scenes[i], what[c], &w, &h);
            if (img && w <= cell && h == heights[i]) {
                blit(sheet, sheet_w, img, w, h, x0, y0, cell);
            } else {
                /* Not rendered (the scene did not load): dark red. */
                for (int y = 0; y < heights[i]; y++)
                    for (int x = 0; x < cell; x++) {
                        float *p = sheet + 3 * ((size_t)(y0 + y) * sheet_w + x0 + x);
                        p[0] = 0.05f;
                        p[1] = p[2] = 0.0f;
                    }
            }
            free(img);
        }
        y0 += heights[i] + SHEET_GAP;
    }
    int rc = mf_png_write_preview(png, sheet_w, sheet_h, sheet, 0.0f);
    if (rc < 0)
        fprintf(stderr, "bench_scenes: cannot write %s: %s\n", png, mf_strerror(rc));
    free(sheet);
    free(heights);
    return rc < 0;
}

/* Reads the whole file once (the floor any loader has to pay). */
static double read_bytes(const char *path, double *mb)
{
    FILE *f = fopen(path, "rb");
    if (f == NULL)
        return -1.0;
    static char buf[1 << 20];
    double t0 = mf_clock_now();
    size_t n, total = 0;
    while ((n = fread(buf, 1, sizeof(buf), f)) > 0)
        total += n;
    double t = mf_clock_now() - t0;
    fclose(f);
    *mb = (double)total / (1024.0 * 1024.0);
    return t;
}

int scenes_ply_main(char **files, int count)
{
    printf("| file | MB | triangles | read bytes once, ms | mf_ply_read, ms | mf_ply_read, ms "
           "per MB | ratio to reading |\n|---|---|---|---|---|---|---|\n");
    for (int i = 0; i < count; i++) {
        double mb;
        read_bytes(files[i], &mb); /* warm the page cache, so both timings read from memory */
        double t_read = read_bytes(files[i], &mb);
        if (t_read < 0) {
            fprintf(stderr, "bench_scenes: cannot read %s\n", files[i]);
            return 1;
        }
        struct mf_mesh mesh;
        char err[1024];
        double t0 = mf_clock_now();
        if (mf_ply_read(&mesh, files[i], err, sizeof(err)) < 0) {
            fprintf(stderr, "bench_scenes: %s\n", err);
            return 1;
        }
        double t_ply = mf_clock_now() - t0;
        const char *shown = strstr(files[i], "scenes/");
        printf("| %s | %.2f | %zu | %.2f | %.2f | %.2f | %.1f |\n", shown ? shown + 7 : files[i],
               mb, mesh.triangle_count, 1e3 * t_read, 1e3 * t_ply, 1e3 * t_ply / mb,
               t_ply / fmax(t_read, 1e-9));
        mf_mesh_close(&mesh);
    }
    return 0;
}
