#!/usr/bin/env bash
# A stable measure for changes too small for wall time: instruction count of one whole run
# (200k-triangle irregular torus -> 2000 vertices, one thread) under callgrind.
# Usage: bench/callgrind.sh [N]
set -euo pipefail
cd "$(dirname "$0")/.."
command -v valgrind >/dev/null || { export DEBIAN_FRONTEND=noninteractive; apt-get install -y -q valgrind >/dev/null; }
scripts/build.sh >/dev/null
dir=$(mktemp -d)
# No tuned heap (tools/meshcvd.cpp): valgrind cannot grow a heap that never maps large blocks.
MESHCVD_HUGE_PAGES=0 valgrind --tool=callgrind --callgrind-out-file="$dir/cg.out" build/meshcvd --demo -n "${1:-2000}" --threads 1 \
  --quiet -o "$dir/out.ply" 2>"$dir/vg.log"
grep -E "Collected" "$dir/vg.log" | sed 's/.*Collected : /instructions: /'
callgrind_annotate "$dir/cg.out" 2>/dev/null | sed -n '1,40p' | grep -E "^\s*[0-9,]+ .*(meshcvd|\?\?\?)" | head -n 15 || true
rm -rf "$dir"
