#!/usr/bin/env bash
# Sets up, builds and renders the bundled Cornell box demo into out/ with the
# default estimator (multiplexed MLT) through the embedded farm: a
# coordinator and a worker started on a loopback port for this one render.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
"$here/scripts/setup.sh" "$here/build"
mkdir -p "$here/out"
"$here/build/cli/metrofarm" render "$here/scenes/cornell-box.json" --time 30 \
  -o "$here/out/cornell-box.exr" "$@"
