#!/usr/bin/env bash
# The caustic pass (issue 17) on two ../shared scenes at reduced resolution:
# volumetric-caustic with its medium switched off and coffee. For each:
#
#  - a reference: the mean of 4 renders by BDPT + the caustic pass (seeds
#    1-4, many iterations), our own consistent estimator's long run, kept in
#    build/references (made once);
#  - 4 renders by BDPT alone (the pass off) at the same seeds, and
#    bench_tiles' tile-by-tile comparison of the two (is BDPT short
#    anywhere, beyond the noise?), written next to the reference;
#  - error against time (bench/error_vs_time/run.py) for BDPT and MMLT with
#    and without the pass, into docs/error-vs-time.
#
# metrofarm has no participating media yet: the volumetric scene is a copy
# derived under build/scenes with its media removed
# (bench/error_vs_time/strip_media.py); the third-party scene itself is
# not copied into the repository. About 30 minutes on 2 cores (more under
# load: the references' renders are sized in samples, not seconds).
#
#   bench/caustics.sh [volumetric|coffee]...   (default: both)
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cli="$here/build/cli/metrofarm"
tiles="$here/build/bench/bench_tiles"
run="$here/bench/error_vs_time/run.py"
refs="$here/build/references"
shared="$here/../shared/scenes"
mkdir -p "$refs" "$here/build/scenes"

# name scene WxH spp iterations bdpt_spp
measure() {
  local name=$1 scene=$2 res=$3 spp=$4 its=$5 bspp=$6 pass="" alone=""
  for k in 1 2 3 4; do
    local p="$refs/$name-pass-$k.exr" b="$refs/$name-bdpt-$k.exr"
    [ -f "$p" ] || nice "$cli" render "$scene" --algo bdpt --caustics on --spp "$spp" \
      --caustic-iterations "$its" --seed "$k" --resolution "$res" -o "$p" --quiet >"${p%.exr}.log" 2>&1
    [ -f "$b" ] || nice "$cli" render "$scene" --algo bdpt --caustics off --spp "$bspp" \
      --seed "$((k + 10))" --resolution "$res" -o "$b" --quiet >"${b%.exr}.log" 2>&1
    pass="$pass${pass:+,}$p"
    alone="$alone${alone:+,}$b"
  done
  "$tiles" --mask-above 5 --list --mean "$refs/$name.exr" "$alone" "$pass" | tee "$refs/$name-tiles.txt"
  nice python3 "$run" --scene "$scene" --reference "$refs/$name.exr" --name "$name" \
    --mask-above 5 --budgets 8,16,32 --resolution "$res" \
    --algorithms bdpt-caustics,bdpt+caustics,mmlt-caustics,mmlt+caustics
}

for what in "${@:-volumetric coffee}"; do
  for w in $what; do
    case $w in
      volumetric)
        derived="$here/build/scenes/volumetric-caustic-nomedium.pbrt"
        python3 "$here/bench/error_vs_time/strip_media.py" \
          "$shared/volumetric-caustic/scene-v4.pbrt" "$derived"
        measure volumetric-caustic-nomedium "$derived" 160x160 64 64 32 ;;
      coffee)
        measure coffee "$shared/coffee/scene-v4.pbrt" 80x100 256 64 128 ;;
      *) echo "bench/caustics.sh: unknown scene '$w' (volumetric, coffee)" >&2; exit 2 ;;
    esac
  done
done
