#!/usr/bin/env bash
# Sets up, builds and renders the bundled Cornell box demo into out/.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
"$here/scripts/setup.sh" "$here/build"
mkdir -p "$here/out"
"$here/build/cli/metrofarm" render "$here/scenes/cornell-box.json" --algo bdpt --spp 64 \
  -o "$here/out/cornell-box.exr" "$@"
