/* pbrt-v4 materials and textures: Material, MakeNamedMaterial,
 * NamedMaterial and Texture (docs/scene-format.md). */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "base/array.h"
#include "base/error.h"
#include "base/log.h"
#include "render/pbrt_parse.h"
#include "render/texture.h"

static int32_t find_texture(const struct mf_pbrt_parser *p, const char *name, int is_float)
{
    for (size_t i = p->texture_count; i-- > 0;)
        if (p->textures[i].is_float == is_float && strcmp(p->textures[i].name, name) == 0)
            return p->textures[i].texture;
    return -1;
}

/* A parameter that is either a value or a named texture: a texture sets
 * the material's slot, a value goes to *value (untouched when absent).
 * Returns 1 when the parameter was given as a texture. */
static int texture_ref(struct mf_pbrt_parser *p, struct mf_pbrt_params *ps, const char *name,
                       int is_float, struct mf_material *m, enum mf_material_slot slot)
{
    struct mf_pbrt_param *pr = mf_pbrt_find(ps, name);
    if (pr == NULL || strcmp(pr->type, "texture") != 0)
        return 0;
    if (pr->nstr != 1)
        return mf_pbrt_fail(p, pr->line, "parameter \"texture %s\": expected one texture name",
                            name);
    int32_t t = find_texture(p, pr->strs[0], is_float);
    if (t < 0)
        return mf_pbrt_fail(p, pr->line, "parameter \"texture %s\": no %s texture \"%s\" was made",
                            name, is_float ? "float" : "spectrum", pr->strs[0]);
    m->tex[slot] = t;
    m->textured = 1;
    return 1;
}

static int material_rgb(struct mf_pbrt_parser *p, struct mf_pbrt_params *ps, const char *name,
                        struct mf_material *m, enum mf_material_slot slot, struct mf_rgb *value)
{
    int rc = texture_ref(p, ps, name, 0, m, slot);
    return rc != 0 ? (rc < 0 ? rc : 0) : mf_pbrt_rgb(p, ps, name, value);
}

/* One roughness parameter (a float or a float texture) into alpha slot. */
static int roughness_param(struct mf_pbrt_parser *p, struct mf_pbrt_params *ps, const char *name,
                           struct mf_material *m, enum mf_material_slot slot, double *value,
                           int *given)
{
    int rc = texture_ref(p, ps, name, 1, m, slot);
    if (rc != 0)
        return rc < 0 ? rc : (*given = 1, 0);
    struct mf_pbrt_param *pr = mf_pbrt_find(ps, name);
    if (pr == NULL)
        return 0;
    *given = 1;
    m->tex[slot] = -1;
    return mf_pbrt_float(p, ps, name, value);
}

/* roughness / uroughness / vroughness and remaproughness, as pbrt-v4 reads
 * them for conductors, dielectrics and coats. */
static int material_roughness(struct mf_pbrt_parser *p, struct mf_pbrt_params *ps, const char *type,
                              int line, struct mf_material *m)
{
    double r = 0.0, ru = 0.0, rv = 0.0;
    int gr = 0, gu = 0, gv = 0, remap = 1, rc;
    if ((rc = roughness_param(p, ps, "roughness", m, MF_SLOT_ALPHA_U, &r, &gr)) < 0)
        return rc;
    m->tex[MF_SLOT_ALPHA_V] = m->tex[MF_SLOT_ALPHA_U];
    if ((rc = roughness_param(p, ps, "uroughness", m, MF_SLOT_ALPHA_U, &ru, &gu)) < 0 ||
        (rc = roughness_param(p, ps, "vroughness", m, MF_SLOT_ALPHA_V, &rv, &gv)) < 0 ||
        (rc = mf_pbrt_bool(p, ps, "remaproughness", &remap)) < 0)
        return rc;
    double au = gu ? ru : r, av = gv ? rv : r;
    if (remap) {
        /* pbrt-v4's RoughnessToAlpha. */
        au = sqrt(fmax(au, 0.0));
        av = sqrt(fmax(av, 0.0));
    }
    if (au < 0 || av < 0 || au > 1 || av > 1)
        return mf_pbrt_fail(p, line, "Material \"%s\": roughness must give an alpha in [0, 1]",
                            type);
    m->alpha_u = (float)au;
    m->alpha_v = (float)av;
    m->remap_roughness = remap;
    (void)gr;
    return 0;
}

static int material_conductor(struct mf_pbrt_parser *p, struct mf_pbrt_params *ps, int line,
                              struct mf_material *m)
{
    m->albedo = mf_rgb(1, 1, 1);
    /* pbrt-v4's default conductor is copper. */
    m->eta = mf_rgb(0.200438f, 0.924033f, 1.10221f);
    m->k = mf_rgb(3.91295f, 2.45285f, 2.14219f);
    if (mf_pbrt_find(ps, "reflectance"))
        return mf_pbrt_fail(p, line,
                            "Material \"conductor\": \"reflectance\" is not supported yet; give "
                            "\"eta\" and \"k\"");
    int rc;
    if ((rc = mf_pbrt_rgb(p, ps, "eta", &m->eta)) < 0 || (rc = mf_pbrt_rgb(p, ps, "k", &m->k)) < 0)
        return rc;
    return material_roughness(p, ps, "conductor", line, m);
}

static int material_dielectric(struct mf_pbrt_parser *p, struct mf_pbrt_params *ps, int line,
                               struct mf_material *m)
{
    double eta = 1.5;
    int rc;
    struct mf_pbrt_param *e = mf_pbrt_find(ps, "eta");
    if (e && strcmp(e->type, "spectrum") == 0)
        return mf_pbrt_fail(p, line,
                            "Material \"dielectric\": a dispersive (spectrum) eta is not "
                            "supported yet; give \"float eta\"");
    if ((rc = mf_pbrt_float(p, ps, "eta", &eta)) < 0 ||
        (rc = material_roughness(p, ps, "dielectric", line, m)) < 0)
        return rc;
    if (!(eta > 0.0) || eta == 1.0)
        return mf_pbrt_fail(p, line, "Material \"dielectric\": eta must be positive and not 1");
    m->ior = (float)eta;
    return 0;
}

static int material_coated(struct mf_pbrt_parser *p, struct mf_pbrt_params *ps, int line,
                           struct mf_material *m)
{
    double eta = 1.5, thickness = 0.01, g = 0.0, ignored;
    struct mf_rgb albedo = mf_rgb(0, 0, 0);
    m->albedo = mf_rgb(0.5f, 0.5f, 0.5f);
    int rc;
    if ((rc = material_rgb(p, ps, "reflectance", m, MF_SLOT_ALBEDO, &m->albedo)) < 0 ||
        (rc = material_roughness(p, ps, "coateddiffuse", line, m)) < 0 ||
        (rc = mf_pbrt_float(p, ps, "eta", &eta)) < 0 ||
        (rc = mf_pbrt_float(p, ps, "thickness", &thickness)) < 0 ||
        (rc = mf_pbrt_rgb(p, ps, "albedo", &albedo)) < 0 ||
        (rc = mf_pbrt_float(p, ps, "g", &g)) < 0 ||
        (rc = mf_pbrt_float(p, ps, "maxdepth", &ignored)) < 0 ||
        (rc = mf_pbrt_float(p, ps, "nsamples", &ignored)) < 0)
        return rc;
    if (!mf_rgb_is_black(albedo))
        return mf_pbrt_fail(p, line,
                            "Material \"coateddiffuse\": a scattering coat (\"albedo\" > 0) is "
                            "not supported yet");
    if (!(eta > 0.0) || eta == 1.0 || !(thickness >= 0.0))
        return mf_pbrt_fail(p, line,
                            "Material \"coateddiffuse\": eta must be positive and not 1, "
                            "thickness not negative");
    m->ior = (float)eta;
    m->thickness = (float)thickness;
    return 0;
}

static int material_transmission(struct mf_pbrt_parser *p, struct mf_pbrt_params *ps,
                                 struct mf_material *m)
{
    double scale = 1.0;
    m->albedo = m->transmittance = mf_rgb(0.25f, 0.25f, 0.25f);
    int rc;
    if ((rc = material_rgb(p, ps, "reflectance", m, MF_SLOT_ALBEDO, &m->albedo)) < 0 ||
        (rc = material_rgb(p, ps, "transmittance", m, MF_SLOT_TRANSMITTANCE, &m->transmittance)) <
            0 ||
        (rc = mf_pbrt_float(p, ps, "scale", &scale)) < 0)
        return rc;
    m->albedo = mf_rgb_scale(m->albedo, (float)scale);
    m->transmittance = mf_rgb_scale(m->transmittance, (float)scale);
    /* A textured slot is scaled by a scale texture over it. */
    static const enum mf_material_slot slots[] = {MF_SLOT_ALBEDO, MF_SLOT_TRANSMITTANCE};
    for (int i = 0; i < 2 && scale != 1.0; i++) {
        if (m->tex[slots[i]] < 0)
            continue;
        struct mf_texture k = {.type = MF_TEXTURE_CONSTANT,
                               .value = {(float)scale, (float)scale, (float)scale}};
        int c = mf_scene_add_texture(p->scene, &k);
        struct mf_texture t = {.type = MF_TEXTURE_SCALE, .a = m->tex[slots[i]], .b = c};
        int idx = c < 0 ? c : mf_scene_add_texture(p->scene, &t);
        if (idx < 0)
            return idx;
        m->tex[slots[i]] = idx;
    }
    return 0;
}

static int add_material(struct mf_pbrt_parser *p, struct mf_pbrt_params *ps, const char *type,
                        int line, int *out)
{
    struct mf_material m;
    int rc = 0;
    if (strcmp(type, "diffuse") == 0) {
        mf_material_init(&m, MF_MATERIAL_DIFFUSE);
        m.albedo = mf_rgb(0.5f, 0.5f, 0.5f);
        rc = material_rgb(p, ps, "reflectance", &m, MF_SLOT_ALBEDO, &m.albedo);
    } else if (strcmp(type, "conductor") == 0) {
        mf_material_init(&m, MF_MATERIAL_CONDUCTOR);
        rc = material_conductor(p, ps, line, &m);
    } else if (strcmp(type, "dielectric") == 0) {
        mf_material_init(&m, MF_MATERIAL_DIELECTRIC);
        rc = material_dielectric(p, ps, line, &m);
    } else if (strcmp(type, "coateddiffuse") == 0) {
        mf_material_init(&m, MF_MATERIAL_COATED_DIFFUSE);
        rc = material_coated(p, ps, line, &m);
    } else if (strcmp(type, "diffusetransmission") == 0) {
        mf_material_init(&m, MF_MATERIAL_DIFFUSE_TRANSMISSION);
        rc = material_transmission(p, ps, &m);
    } else {
        return mf_pbrt_fail(p, line,
                            "Material \"%s\" is not supported yet (diffuse, coateddiffuse, "
                            "diffusetransmission, conductor and dielectric are)",
                            type);
    }
    if (rc < 0)
        return rc;
    if ((rc = texture_ref(p, ps, "displacement", 1, &m, MF_SLOT_BUMP)) < 0)
        return rc;
    if (rc == 0 && mf_pbrt_find(ps, "displacement"))
        return mf_pbrt_fail(p, line, "Material \"%s\": \"displacement\" must be a float texture",
                            type);
    if (mf_pbrt_find(ps, "normalmap"))
        return mf_pbrt_fail(p, line, "Material \"%s\": \"normalmap\" is not supported yet", type);
    mf_pbrt_warn_unused(p, ps, "Material");
    int idx = mf_scene_add_material(p->scene, &m);
    if (idx < 0)
        return idx;
    *out = idx;
    return 0;
}

/* The value of a texture's operand parameter as a texture: a named texture
 * of the same kind, a given value, or the default, made constant. */
static int operand(struct mf_pbrt_parser *p, struct mf_pbrt_params *ps, const char *name,
                   int is_float, float def, int32_t *out)
{
    struct mf_pbrt_param *pr = mf_pbrt_find(ps, name);
    if (pr != NULL && strcmp(pr->type, "texture") == 0) {
        if (pr->nstr != 1 || (*out = find_texture(p, pr->strs[0], is_float)) < 0)
            return mf_pbrt_fail(p, pr->line,
                                "parameter \"texture %s\": no %s texture \"%s\" was made", name,
                                is_float ? "float" : "spectrum", pr->nstr ? pr->strs[0] : "");
        return 0;
    }
    struct mf_texture t = {.type = MF_TEXTURE_CONSTANT, .value = {def, def, def}};
    int rc = mf_pbrt_rgb(p, ps, name, &t.value);
    if (rc < 0)
        return rc;
    if ((rc = mf_scene_add_texture(p->scene, &t)) < 0)
        return rc;
    *out = rc;
    return 0;
}

/* Reads an image file once per (path, encoding) and adds it to the scene. */
static int load_image(struct mf_pbrt_parser *p, int line, const char *file, const char *encoding,
                      int32_t *out)
{
    char full[4096], why[700];
    if (mf_pbrt_resolve(p, file, full, sizeof(full)) < 0)
        return mf_pbrt_fail(p, line, "Texture: image \"%.300s\" is not one of the scene's files",
                            file);
    enum mf_teximage_encoding enc;
    float gamma;
    if (mf_loader_encoding(encoding, &enc, &gamma) < 0)
        return mf_pbrt_fail(p, line, "Texture: encoding \"%s\" is not one of sRGB, linear, gamma G",
                            encoding);
    int rc = mf_loader_image(&p->images, p->scene, full, enc, gamma, out, why, sizeof(why));
    if (rc == MF_ENOMEM)
        return rc;
    return rc < 0 ? mf_pbrt_fail(p, line, "Texture: %s", why) : 0;
}

static int texture_imagemap(struct mf_pbrt_parser *p, struct mf_pbrt_params *ps, int line,
                            struct mf_texture *t)
{
    char file[2048] = "", encoding[64] = "sRGB", wrap[32] = "repeat";
    double scale = 1.0;
    int invert = 0, rc;
    if ((rc = mf_pbrt_string(p, ps, "filename", file, sizeof(file))) < 0 ||
        (rc = mf_pbrt_string(p, ps, "encoding", encoding, sizeof(encoding))) < 0 ||
        (rc = mf_pbrt_string(p, ps, "wrap", wrap, sizeof(wrap))) < 0 ||
        (rc = mf_pbrt_float(p, ps, "scale", &scale)) < 0 ||
        (rc = mf_pbrt_bool(p, ps, "invert", &invert)) < 0)
        return rc;
    /* Filtering changes only how the image is blurred: bilinear here. */
    mf_pbrt_find(ps, "filter");
    mf_pbrt_find(ps, "maxanisotropy");
    if (file[0] == '\0')
        return mf_pbrt_fail(p, line, "Texture \"imagemap\": needs \"string filename\"");
    t->type = MF_TEXTURE_IMAGE;
    t->scale = (float)scale;
    t->invert = invert;
    if (mf_loader_wrap(wrap, &t->wrap) < 0)
        return mf_pbrt_fail(p, line, "Texture \"imagemap\": wrap \"%s\" is not supported yet",
                            wrap);
    return load_image(p, line, file, encoding, &t->image);
}

static int texture_class(struct mf_pbrt_parser *p, struct mf_pbrt_params *ps, const char *cls,
                         int is_float, int line, struct mf_texture *t)
{
    double dim = 2.0;
    int rc;
    if (strcmp(cls, "imagemap") == 0)
        return texture_imagemap(p, ps, line, t);
    if (strcmp(cls, "checkerboard") == 0) {
        t->type = MF_TEXTURE_CHECKER;
        if ((rc = mf_pbrt_float(p, ps, "dimension", &dim)) < 0)
            return rc;
        if (dim != 2.0)
            return mf_pbrt_fail(p, line,
                                "Texture \"checkerboard\": only \"dimension\" 2 is supported");
        if ((rc = operand(p, ps, "tex1", is_float, 1.0f, &t->a)) < 0)
            return rc;
        return operand(p, ps, "tex2", is_float, 0.0f, &t->b);
    }
    if (strcmp(cls, "scale") == 0) {
        t->type = MF_TEXTURE_SCALE;
        if ((rc = operand(p, ps, "tex", is_float, 1.0f, &t->a)) < 0)
            return rc;
        return operand(p, ps, "scale", 1, 1.0f, &t->b);
    }
    if (strcmp(cls, "mix") == 0) {
        t->type = MF_TEXTURE_MIX;
        if ((rc = operand(p, ps, "tex1", is_float, 0.0f, &t->a)) < 0 ||
            (rc = operand(p, ps, "tex2", is_float, 1.0f, &t->b)) < 0)
            return rc;
        return operand(p, ps, "amount", 1, 0.5f, &t->c);
    }
    if (strcmp(cls, "constant") == 0) {
        t->type = MF_TEXTURE_CONSTANT;
        t->value = mf_rgb(1, 1, 1);
        return mf_pbrt_rgb(p, ps, "value", &t->value);
    }
    return mf_pbrt_fail(
        p, line,
        "Texture class \"%s\" is not supported yet (imagemap, checkerboard, scale, mix "
        "and constant are)",
        cls);
}

/* Texture "name" "float"|"spectrum" "class" params... */
int mf_pbrt_texture(struct mf_pbrt_parser *p, int line)
{
    char name[128], kind[32], cls[64], mapping[32] = "uv";
    int rc;
    if ((rc = mf_pbrt_expect_string(p, "Texture", name, sizeof(name))) < 0 ||
        (rc = mf_pbrt_expect_string(p, "Texture", kind, sizeof(kind))) < 0 ||
        (rc = mf_pbrt_expect_string(p, "Texture", cls, sizeof(cls))) < 0)
        return rc;
    int is_float = strcmp(kind, "float") == 0;
    if (!is_float && strcmp(kind, "spectrum") != 0)
        return mf_pbrt_fail(p, line, "Texture \"%s\": type \"%s\" is not float or spectrum", name,
                            kind);
    struct mf_pbrt_params ps;
    if ((rc = mf_pbrt_read_params(p, &ps)) < 0) {
        mf_pbrt_params_free(&ps);
        return rc;
    }
    struct mf_texture t = {.su = 1, .sv = 1, .scale = 1, .image = -1, .a = -1, .b = -1, .c = -1};
    double su = 1, sv = 1, du = 0, dv = 0;
    if ((rc = mf_pbrt_string(p, &ps, "mapping", mapping, sizeof(mapping))) == 0 &&
        strcmp(mapping, "uv") != 0)
        rc = mf_pbrt_fail(p, line, "Texture \"%s\": mapping \"%s\" is not supported yet (uv is)",
                          name, mapping);
    if (rc == 0 && (rc = mf_pbrt_float(p, &ps, "uscale", &su)) == 0 &&
        (rc = mf_pbrt_float(p, &ps, "vscale", &sv)) == 0 &&
        (rc = mf_pbrt_float(p, &ps, "udelta", &du)) == 0 &&
        (rc = mf_pbrt_float(p, &ps, "vdelta", &dv)) == 0)
        rc = texture_class(p, &ps, cls, is_float, line, &t);
    if (rc == 0)
        mf_pbrt_warn_unused(p, &ps, "Texture");
    mf_pbrt_params_free(&ps);
    if (rc < 0)
        return rc;
    t.su = (float)su;
    t.sv = (float)sv;
    t.du = (float)du;
    t.dv = (float)dv;
    if ((rc = mf_scene_add_texture(p->scene, &t)) < 0)
        return rc;
    if (mf_array_reserve((void **)&p->textures, &p->texture_cap, p->texture_count + 1,
                         sizeof(*p->textures)) < 0)
        return MF_ENOMEM;
    struct mf_pbrt_named_texture *nt = &p->textures[p->texture_count++];
    snprintf(nt->name, sizeof(nt->name), "%s", name);
    nt->is_float = is_float;
    nt->texture = rc;
    return 0;
}

int mf_pbrt_material(struct mf_pbrt_parser *p, int line, int named)
{
    char name[128] = "", type[64];
    int rc;
    if (named && (rc = mf_pbrt_expect_string(p, "MakeNamedMaterial", name, sizeof(name))) < 0)
        return rc;
    if (!named && (rc = mf_pbrt_expect_string(p, "Material", type, sizeof(type))) < 0)
        return rc;
    struct mf_pbrt_params ps;
    if ((rc = mf_pbrt_read_params(p, &ps)) < 0) {
        mf_pbrt_params_free(&ps);
        return rc;
    }
    if (named) {
        struct mf_pbrt_param *t = mf_pbrt_find(&ps, "type");
        if (t == NULL || t->nstr != 1) {
            mf_pbrt_params_free(&ps);
            return mf_pbrt_fail(p, line, "MakeNamedMaterial \"%s\": needs \"string type\"", name);
        }
        snprintf(type, sizeof(type), "%s", t->strs[0]);
    }
    int idx = 0;
    rc = add_material(p, &ps, type, line, &idx);
    mf_pbrt_params_free(&ps);
    if (rc < 0)
        return rc;
    if (!named) {
        p->gs.material = idx;
        return 0;
    }
    if (mf_array_reserve((void **)&p->names, &p->name_cap, p->name_count + 1, sizeof(*p->names)) <
        0)
        return MF_ENOMEM;
    snprintf(p->names[p->name_count].name, sizeof(p->names[0].name), "%s", name);
    p->names[p->name_count++].material = idx;
    return mf_scene_name_material(p->scene, (size_t)idx, name);
}

int mf_pbrt_named_material(struct mf_pbrt_parser *p, int line)
{
    char name[128];
    int rc = mf_pbrt_expect_string(p, "NamedMaterial", name, sizeof(name));
    if (rc < 0)
        return rc;
    for (size_t i = p->name_count; i-- > 0;)
        if (strcmp(p->names[i].name, name) == 0) {
            p->gs.material = p->names[i].material;
            return 0;
        }
    return mf_pbrt_fail(p, line, "NamedMaterial \"%s\": no such material was made", name);
}
