#!/usr/bin/env bash
# The four scenes of docs/error-vs-time: references (made once, kept in
# build/references) and the runs. About 85 minutes on 2 cores.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
run="$here/bench/error_vs_time/run.py"
refs="$here/build/references"
mkdir -p "$refs"
shared="$here/../shared/scenes"
[ -f "$refs/cornell-box.exr" ] ||
  python3 "$run" --scene "$here/scenes/cornell-box.json" --make-reference "$refs/cornell-box.exr" --algo pt --spp 4096
[ -f "$refs/door-ajar.exr" ] ||
  python3 "$run" --scene "$here/scenes/door-ajar.json" --make-reference "$refs/door-ajar.exr" --algo bdpt --spp 8192
python3 "$run" --scene "$here/scenes/cornell-box.json" --reference "$refs/cornell-box.exr" \
  --name demo-cornell-box --mask-above 5
python3 "$run" --scene "$here/scenes/door-ajar.json" --reference "$refs/door-ajar.exr" \
  --name door-ajar --mask-above 5
if [ -d "$shared" ]; then
  python3 "$run" --scene "$shared/cornell-box/scene-v4.pbrt" --reference "$shared/cornell-box/TungstenRender.exr" \
    --name shared-cornell-box --mask-above 5 --budgets 8,16,32
  python3 "$run" --scene "$shared/veach-mis/scene-v4.pbrt" --reference "$shared/veach-mis/TungstenRender.exr" \
    --name veach-mis --mask-above 5 --budgets 8,16,32
  # The published reference differs by the model (docs/scenes.md): the
  # estimate is measured against a metrofarm render at reduced resolution.
  [ -f "$refs/veach-mis-320x180.exr" ] ||
    python3 "$run" --scene "$shared/veach-mis/scene-v4.pbrt" --make-reference "$refs/veach-mis-320x180.exr" \
      --algo bdpt --spp 4096 --resolution 320x180 --seed 3
  python3 "$run" --scene "$shared/veach-mis/scene-v4.pbrt" --reference "$refs/veach-mis-320x180.exr" \
    --name veach-mis-mcmc --mask-above 5 --budgets 8,16,32 --resolution 320x180 --algorithms pssmlt,mmlt,farm-2
fi
