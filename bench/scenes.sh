#!/usr/bin/env bash
# Runs bench_scenes on every scene under ../shared/scenes, one process per
# scene (so that each peak memory is that scene's own), then writes the
# table into docs/scenes.md (between its bench markers, keeping the text
# around them) and the contact sheet to docs/scenes-contact-sheet.png.
# Also times the PLY reader on the smallest and largest PLY files.
#
#   bench/scenes.sh [BUILD_DIR] [SECONDS_PER_ALGORITHM]
#
# Per-scene images, rows and logs stay in BUILD_DIR/bench-scenes.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
build="${1:-$here/build}"
seconds="${2:-20}"
scenes_dir="$here/../shared/scenes"
bin="$build/bench/bench_scenes"
out="$build/bench-scenes"
doc="$here/docs/scenes.md"

[ -x "$bin" ] || { echo "scenes.sh: build $bin first" >&2; exit 1; }
[ -d "$scenes_dir" ] || { echo "scenes.sh: no scenes at $scenes_dir" >&2; exit 1; }
rm -rf "$out"
mkdir -p "$out"

names=()
for dir in "$scenes_dir"/*; do
  [ -d "$dir" ] || continue
  name="$(basename "$dir")"
  [ -f "$dir/scene-v4.pbrt" ] || continue
  names+=("$name")
  echo "scenes.sh: $name" >&2
  "$bin" scene "$dir" "$out" --seconds "$seconds" >"$out/$name.log" 2>&1 ||
    echo "| $name | bench failed: see $out/$name.log | | | | | | | | | | | | | |" >"$out/$name.row"
done
"$bin" sheet "$here/docs/scenes-contact-sheet.png" "$out" "${names[@]}"

# The PLY reader against reading the same bytes, from the smallest file to
# the largest: the smallest, the quartiles, and the three largest.
mapfile -t plys < <(find "$scenes_dir" -name '*.ply' -printf '%s %p\n' | sort -n | awk '{print $2}')
n=${#plys[@]}
"$bin" ply "${plys[0]}" "${plys[n/4]}" "${plys[n/2]}" "${plys[3*n/4]}" "${plys[@]:n-3:3}" \
  >"$out/ply.md"

{
  echo "<!-- bench:begin (written by bench/scenes.sh; edit outside the markers) -->"
  echo
  echo "Run of $(date -u +%Y-%m-%d): \`bench/scenes.sh $(realpath --relative-to="$here" "$build") $seconds\` on $(nproc) cores"
  echo "($(lscpu | sed -n 's/^Model name: *//p')), commit $(git -C "$here" rev-parse --short HEAD)."
  echo
  echo "| scene | loads | load s | BVH s | peak MiB (load / BVH / end) | triangles |" \
    "PT | BDPT | MMLT | PT ÷ ref | BDPT ÷ ref | MMLT ÷ ref | PT vs MMLT tiles | PT vs BDPT tiles | notes |"
  echo "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"
  for name in "${names[@]}"; do cat "$out/$name.row"; done
  echo
  echo "PLY reading (warm page cache):"
  echo
  cat "$out/ply.md"
  echo
  echo "<!-- bench:end -->"
} >"$out/table.md"

if [ -f "$doc" ] && grep -q 'bench:begin' "$doc"; then
  awk -v table="$out/table.md" '
    /bench:begin/ { while ((getline line < table) > 0) print line; skip = 1; next }
    /bench:end/ { skip = 0; next }
    !skip { print }' "$doc" >"$doc.tmp"
  mv "$doc.tmp" "$doc"
else
  { echo "# metrofarm on the published scenes"; echo; cat "$out/table.md"; } >"$doc"
fi
echo "scenes.sh: wrote $doc and docs/scenes-contact-sheet.png" >&2
