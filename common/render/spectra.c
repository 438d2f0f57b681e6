#include "render/spectra.h"

#include <string.h>

/* RGB stand-ins for measured metal spectra (silver, gold and copper as
 * measured by Johnson and Christy 1972, aluminium by Rakic 1995): the
 * per-channel eta and k that RGB renderers commonly tabulate for these
 * measurements (the copper entry is the one this importer already used for
 * pbrt-v4's default conductor). They were not re-derived here from the
 * spectra; a spectral renderer and an RGB one differ on these metals by a
 * few per cent in reflectance, most in the blue. */
struct named_spectrum {
    const char *name;
    struct mf_rgb value;
};

static const struct named_spectrum table[] = {
    {"metal-Ag-eta", {0.155265f, 0.116723f, 0.138342f}},
    {"metal-Ag-k", {4.82835f, 3.12225f, 2.14696f}},
    {"metal-Au-eta", {0.143119f, 0.374957f, 1.44248f}},
    {"metal-Au-k", {3.98316f, 2.38572f, 1.60322f}},
    {"metal-Cu-eta", {0.200438f, 0.924033f, 1.10221f}},
    {"metal-Cu-k", {3.91295f, 2.45285f, 2.14219f}},
    {"metal-Al-eta", {1.65746f, 0.880369f, 0.521229f}},
    {"metal-Al-k", {9.22387f, 6.26952f, 4.837f}},
};

int mf_spectrum_named_rgb(const char *name, struct mf_rgb *out)
{
    for (size_t i = 0; i < sizeof(table) / sizeof(table[0]); i++)
        if (strcmp(table[i].name, name) == 0) {
            *out = table[i].value;
            return 1;
        }
    return 0;
}
