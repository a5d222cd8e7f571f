#!/usr/bin/env bash
# Runs every benchmark and prints their tables. Usage: bench/run.sh [--quick]
#   bench_pipeline: whole command per input (per-stage times, peak memory), JSON in build/bench_pipeline.json
#   bench_io, bench_cluster, bench_quality, bench_improve: the stages on their own.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/install-deps.sh
scripts/build.sh
echo "== whole command"
build/bench_pipeline build/meshcvd ${1:-} --json build/bench_pipeline.json
for b in bench_io bench_cluster bench_quality bench_improve; do
  [ -x "build/$b" ] || continue
  echo "== $b"
  "build/$b"
done
