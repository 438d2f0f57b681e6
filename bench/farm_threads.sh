#!/usr/bin/env bash
# Where the embedded farm's CPU goes, by thread (docs/BENCHMARKS.md, "What
# stands in the way of 1.8 M mutations per thread"): one `metrofarm render`
# under `perf record`, then each thread's samples sorted into rendering,
# copies and page faults, statistics, merges and the rest, with its three
# largest symbols ("[unknown]", mostly Embree's stripped library, counts as
# rendering).
#   bench/farm_threads.sh BUILD_DIR SCENE [RESOLUTION] [SECONDS] [OUT_PREFIX]
# Needs perf (Debian: linux-perf). The render's own arguments: MMLT, 2 threads,
# max depth 64, seed 1.
set -euo pipefail
build="$1"
scene="$2"
res="${3:-1024x1024}"
seconds="${4:-20}"
out="${5:-farm-threads}"
perf record -q -F 499 -o "$out.data" "$build/cli/metrofarm" render "$scene" --algo mmlt \
  --time "$seconds" --resolution "$res" --max-depth 64 --threads 2 --seed 1 --quiet \
  -o "$out.exr" >/dev/null 2>"$out.log"
python3 - "$out.json" <<'PY'
import json, sys
r = json.load(open(sys.argv[1]))
e = r["estimators"]
print("chain phase: %.3g M mutations/s over %.2f s; statistics %.2f s" %
      (r["mutations_per_second"] / 1e6, e["chain_seconds"], e["statistics_seconds"]))
PY
perf script -i "$out.data" -F tid,ip,sym 2>/dev/null | awk '{print $1 "\t" $3}' | python3 -c '
import collections, sys
kinds = [
    ("copies and page faults", ("memmove", "memset", "memcpy", "copy_from", "copy_to", "film_take",
                                "pvm_irq", "fault", "mas_walk", "clear_page")),
    ("statistics", ("conv_error", "relmse_with", "integrate", "tile_sums", "pixel_blocks", "rhat",
                    "sort_", "jackknife", "conv_sums", "group_agreement", "group_means")),
    ("merges", ("add_delta", "delta_codec", "merge", "ZSTD", "zstd")),
    ("rendering", ("random_walk", "intersect", "connect", "pss", "camera", "bsdf", "mis_weight",
                   "splat", "sobol", "light_", "chain", "mlt", "bdpt", "geometry", "[unknown]")),
]
per = collections.defaultdict(collections.Counter)
for line in sys.stdin:
    parts = line.rstrip("\n").split("\t")
    if len(parts) == 2:
        per[parts[0]][parts[1]] += 1
rows = []
for tid, c in per.items():
    split = collections.Counter()
    for sym, n in c.items():
        split[next((k for k, keys in kinds if any(x in sym for x in keys)), "other")] += n
    rows.append((sum(c.values()), tid, split, [s[:28] for s, _ in c.most_common(3)]))
rows.sort(reverse=True)
total = sum(r[0] for r in rows)
print("%d samples at 499 Hz (%.1f s of CPU)" % (total, total / 499.0))
print("%8s %8s  %s" % ("samples", "thread", "split; largest symbols"))
for n, tid, split, top in rows[:12]:
    parts = ", ".join("%s %d" % (k, v) for k, v in split.most_common() if v)
    print("%8d %8s  %s; %s" % (n, tid, parts, ", ".join(top)))
'
