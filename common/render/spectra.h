/* pbrt-v4's named spectra that RGB rendering can stand in for: the
 * measured complex indices of refraction of common metals. */
#ifndef MF_RENDER_SPECTRA_H
#define MF_RENDER_SPECTRA_H

#include "base/v3.h"

/* Looks up a name such as "metal-Ag-eta" or "metal-Au-k". Returns 1 and
 * the RGB value, or 0 for a name not in the table. */
int mf_spectrum_named_rgb(const char *name, struct mf_rgb *out);

#endif
