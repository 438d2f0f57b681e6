#!/usr/bin/env bash
# Sets up and runs every test: the full suite on a -Werror build, a format
# check, then the suite again under AddressSanitizer + UBSan (without the
# deploy label: packaging and Slurm test the files around the programs, and
# once is enough; nor the scale label: 48 sanitized worker processes start
# too slowly for its job).
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$here"

echo "== build (-Werror)"
scripts/setup.sh "$here/build" -DMF_WERROR=ON
scripts/setup-deploy.sh
echo "== format"
git ls-files '*.c' '*.h' | xargs clang-format --dry-run -Werror
echo "== tests"
ctest --test-dir "$here/build" --output-on-failure -j2

echo "== build (address + undefined sanitizers)"
scripts/setup.sh "$here/build-asan" -DMF_WERROR=ON -DMF_SANITIZE=ON
echo "== tests under sanitizers"
ASAN_OPTIONS=detect_leaks=1:abort_on_error=1 UBSAN_OPTIONS=print_stacktrace=1 \
  ctest --test-dir "$here/build-asan" --output-on-failure -j2 -LE 'deploy|scale'

echo "== fuzzing (a short, bounded run of each target; longer runs: docs/fuzzing.md)"
scripts/fuzz.sh 15
