#!/usr/bin/env bash
# The scenes of docs/error-vs-time: references (made once, kept in
# build/references) and the runs. About two and a half hours on 2 cores.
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
# The estimate against the truth: MCMC only (in-process and through the
# embedded farm on 2 local workers), against PT references whose own noise
# is measured by an independent quarter-spp render (REF.json) and
# subtracted (run.py).
mcmc="pssmlt,mmlt,farm-2,farm-pssmlt-2"
evt=(--mask-above 5 --budgets 8,16,32 --run-seed 1 --algorithms "$mcmc")
[ -f "$refs/demo-cornell-box-pt.json" ] ||
  python3 "$run" --scene "$here/scenes/cornell-box.json" --make-reference "$refs/demo-cornell-box-pt.exr" \
    --algo pt --spp 4096 --check-spp 1024 --seed 3 --mask-above 5
python3 "$run" --scene "$here/scenes/cornell-box.json" --reference "$refs/demo-cornell-box-pt.exr" \
  --name demo-cornell-box-mcmc "${evt[@]}"
[ -f "$refs/door-ajar-pt.json" ] ||
  python3 "$run" --scene "$here/scenes/door-ajar.json" --make-reference "$refs/door-ajar-pt.exr" \
    --algo pt --spp 8192 --check-spp 2048 --seed 5 --mask-above 5
python3 "$run" --scene "$here/scenes/door-ajar.json" --reference "$refs/door-ajar-pt.exr" \
  --name door-ajar-mcmc "${evt[@]}"
if [ -d "$shared" ]; then
  python3 "$run" --scene "$shared/cornell-box/scene-v4.pbrt" --reference "$shared/cornell-box/TungstenRender.exr" \
    --name shared-cornell-box --mask-above 5 --budgets 8,16,32
  python3 "$run" --scene "$shared/cornell-box/scene-v4.pbrt" --reference "$shared/cornell-box/TungstenRender.exr" \
    --name shared-cornell-box-mcmc "${evt[@]}"
  python3 "$run" --scene "$shared/veach-mis/scene-v4.pbrt" --reference "$shared/veach-mis/TungstenRender.exr" \
    --name veach-mis --mask-above 5 --budgets 8,16,32
  # The published reference differs by the model (docs/scenes.md): the
  # estimate is measured against a metrofarm render at reduced resolution.
  [ -f "$refs/veach-mis-320x180.exr" ] ||
    python3 "$run" --scene "$shared/veach-mis/scene-v4.pbrt" --make-reference "$refs/veach-mis-320x180.exr" \
      --algo bdpt --spp 4096 --resolution 320x180 --seed 3
  python3 "$run" --scene "$shared/veach-mis/scene-v4.pbrt" --reference "$refs/veach-mis-320x180.exr" \
    --name veach-mis-mcmc --mask-above 5 --budgets 8,16,32 --resolution 320x180 --algorithms pssmlt,mmlt,farm-2
  # The same against a reference with the noise check, for the unmasked
  # comparison (relmse_all): the estimate covers every pixel.
  [ -f "$refs/veach-mis-320x180.json" ] ||
    python3 "$run" --scene "$shared/veach-mis/scene-v4.pbrt" --make-reference "$refs/veach-mis-320x180.exr" \
      --algo bdpt --spp 4096 --check-spp 1024 --resolution 320x180 --seed 3 --mask-above 5
  python3 "$run" --scene "$shared/veach-mis/scene-v4.pbrt" --reference "$refs/veach-mis-320x180.exr" \
    --name veach-mis-320x180-mcmc --resolution 320x180 "${evt[@]}"
  # The real scenes at reduced resolution (docs/scenes.md), each against a
  # PT reference of its own at 4096 spp with the noise check.
  for s in coffee:80x100 living-room:160x90 classroom:160x90 staircase:90x160; do
    IFS=: read -r name res <<<"$s"
    [ -d "$shared/$name" ] || continue
    ref="$refs/$name-$res.exr"
    [ -f "${ref%.exr}.json" ] ||
      python3 "$run" --scene "$shared/$name/scene-v4.pbrt" --make-reference "$ref" --algo pt \
        --spp 4096 --check-spp 1024 --seed 3 --resolution "$res" --mask-above 5
    python3 "$run" --scene "$shared/$name/scene-v4.pbrt" --reference "$ref" --name "$name-$res-mcmc" \
      --resolution "$res" "${evt[@]}"
  done
fi
