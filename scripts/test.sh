#!/usr/bin/env bash
# The whole test suite, as CI runs it:
#   1. optimized build (g++) + every GoogleTest suite through ctest;
#   2. clang-14 build with AddressSanitizer + UndefinedBehaviorSanitizer + the same suites;
#   3. every libFuzzer target for a fixed time (FUZZ_SECONDS, default 20 s each), failing on any finding.
# Tests on ../shared/meshes run when that folder exists and print a skip line when it does not.
# Usage: scripts/test.sh [--quick]   (--quick: step 1 only)
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/install-deps.sh
jobs=$(nproc)

echo "== 1/3 optimized build and tests"
scripts/build.sh
ctest --test-dir build --output-on-failure -j "$jobs"
echo "-- install + find_package(meshcvd) from the prefix"
rm -rf build/prefix build/consumer
cmake --install build --prefix build/prefix >/dev/null
cmake -S tests/consumer -B build/consumer -G Ninja -DCMAKE_PREFIX_PATH="$PWD/build/prefix" >/dev/null
cmake --build build/consumer >/dev/null
build/consumer/consumer
[ "${1:-}" = "--quick" ] && exit 0

echo "== 2/3 AddressSanitizer + UndefinedBehaviorSanitizer build and tests"
CC=clang-14 CXX=clang++-14 cmake -S . -B build-asan -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo \
  -DMESHCVD_SANITIZE=ON -DMESHCVD_BUILD_FUZZ=ON -DMESHCVD_BUILD_BENCH=OFF >/dev/null
cmake --build build-asan -j "$jobs"
ASAN_OPTIONS=detect_leaks=1:abort_on_error=1 UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1 \
  MESHCVD_SANITIZED=1 ctest --test-dir build-asan --output-on-failure -j "$jobs"

echo "== 3/3 fuzzing (${FUZZ_SECONDS:-20} s per target)"
mkdir -p build-asan/fuzz-corpus
found=0
for f in build-asan/fuzz_*; do
  [ -x "$f" ] || continue
  name=$(basename "$f")
  mkdir -p "build-asan/fuzz-corpus/$name"
  echo "-- $name"
  if ! ASAN_OPTIONS=detect_leaks=1 "$f" -max_total_time="${FUZZ_SECONDS:-20}" -max_len=4096 -rss_limit_mb=2048 \
       -timeout=10 -print_final_stats=0 "build-asan/fuzz-corpus/$name" >"build-asan/$name.log" 2>&1; then
    tail -n 40 "build-asan/$name.log"
    echo "FUZZ FINDING in $name (log: build-asan/$name.log)"
    found=1
  else
    grep -E "^(#[0-9]+.*DONE|Done)" "build-asan/$name.log" | tail -n 1 || true
  fi
done
[ "$found" = 0 ] || exit 1
echo "fuzzing: no findings"
