#!/usr/bin/env bash
# Instruction counts of MMLT per mutation (docs/BENCHMARKS.md, issue 13):
# one thread of `metrofarm render --algo mmlt --in-process` on the Cornell
# box under callgrind, counting only the chains (mf_chain_run) and the
# per-round statistics, then the split by part (bench/callgrind_split.py).
#   bench/mmlt_profile.sh BUILD_DIR SCENE [OUT_PREFIX]
# The chains' count is repeatable; the statistics' total is not (rounds last
# about a second of wall time, so a slower run makes more of them): compare
# it per round.
set -euo pipefail
build="$1"
scene="$2"
out="${3:-mmlt-profile}"
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
valgrind --tool=callgrind --callgrind-out-file="$out.cg" --toggle-collect=mf_chain_run \
  --toggle-collect=mf_conv_add_batch --toggle-collect=mf_conv_diagnose \
  --toggle-collect=mf_conv_error \
  "$build/cli/metrofarm" render "$scene" --algo mmlt --in-process --threads 1 \
  --resolution 64x64 --mutations-per-pixel 128 --seed 1 --quiet -o "$out.exr" 2>"$out.log"
read -r mutations rounds < <(python3 -c "
import json, sys
d = json.load(open(sys.argv[1]))
print(d['mutations'], len(d['trace']))" "$out.json")
python3 "$here/callgrind_split.py" "$out.cg" "$mutations" "$rounds"
