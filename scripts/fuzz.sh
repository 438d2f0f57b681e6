#!/usr/bin/env bash
# Builds the libFuzzer targets of tests/fuzz with clang (ASan + UBSan) into
# build-fuzz and runs each, one after the other, for SECONDS on its seed
# corpus (tests/fuzz/corpus/<target>; new inputs go to build-fuzz/corpus,
# crashes to build-fuzz/artifacts). Installs clang's fuzzer runtime first
# when it is missing. Exits non-zero if any target found a crash.
#   scripts/fuzz.sh SECONDS [TARGET...]
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
seconds="${1:?usage: scripts/fuzz.sh SECONDS [TARGET...]}"
shift
targets=("$@")
[ ${#targets[@]} -gt 0 ] || targets=(fuzz_frame fuzz_delta fuzz_coord_dispatch fuzz_worker_frames fuzz_scene_json
  fuzz_scene_pbrt fuzz_exr fuzz_teximage)
build="$here/build-fuzz"

"$here/scripts/setup.sh" --packages-only clang libclang-rt-14-dev
CC=clang cmake -S "$here" -B "$build" -DCMAKE_BUILD_TYPE=RelWithDebInfo -DMF_FUZZ=ON >/dev/null
cmake --build "$build" -j"$(nproc)" --target "${targets[@]}" >"$build/build.log" 2>&1 ||
  { tail -40 "$build/build.log" >&2; exit 1; }

failed=()
for t in "${targets[@]}"; do
  mkdir -p "$build/corpus/$t" "$build/artifacts/$t"
  echo "fuzz: $t for ${seconds}s"
  if ! "$build/tests/fuzz/$t" -max_total_time="$seconds" -timeout=10 -rss_limit_mb=2048 \
      -print_final_stats=1 -artifact_prefix="$build/artifacts/$t/" \
      "$build/corpus/$t" "$here/tests/fuzz/corpus/$t" >"$build/$t.log" 2>&1; then
    failed+=("$t")
    grep -E "ERROR|SUMMARY|Test unit written" "$build/$t.log" || tail -20 "$build/$t.log"
  fi
  # The last coverage line and the run's totals.
  grep -E "cov:" "$build/$t.log" | tail -1
  grep -E "^stat::(number_of_executed_units|peak_rss_mb)" "$build/$t.log" || true
done
if [ ${#failed[@]} -gt 0 ]; then
  echo "fuzz: crashes in ${failed[*]} (inputs in $build/artifacts)" >&2
  exit 1
fi
echo "fuzz: ${#targets[@]} targets ran ${seconds}s each without a crash"
