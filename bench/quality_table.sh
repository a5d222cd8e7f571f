#!/usr/bin/env bash
# The quality table of the README: each shared case of ../shared/notes/peers.md through the whole
# command, measured by `meshcvd stats` (Table 1 figures and the symmetric Hausdorff distance).
# Usage: bench/quality_table.sh [extra meshcvd options...]
set -euo pipefail
cd "$(dirname "$0")/.."
bin=${MESHCVD:-build/meshcvd}
shared=${MESHCVD_SHARED:-../shared/meshes}
[ -d "$shared" ] || { echo "skipping: $shared not found"; exit 0; }
tmp=$(mktemp -d)
# nth occurrence of a numeric JSON key (1 = input, 2 = output in `stats --json`)
get() { grep -o "\"$1\": [-0-9.eE+null]*" "$tmp/s.json" | sed -n "${2}p" | sed 's/.*: //'; }
printf "%-22s %6s %7s %8s %8s %8s %6s %6s %9s %9s %s\n" case N "wall s" "min ang" "avg min" "<30 %" Qmin Qavg "Hausd. %" manifold genus
for c in bunny_zipper:300 max_planck_dec:1500 dragon_vrip:20000 elephant_pmp:2000 fandisk_hoppe:2000 igea:10000 horse:5000; do
  m=${c%%:*}; n=${c##*:}
  [ -f "$shared/$m.ply" ] || continue
  s=$(date +%s.%N)
  "$bin" "$shared/$m.ply" -n "$n" -o "$tmp/out.ply" --quiet "$@"
  e=$(date +%s.%N)
  "$bin" stats "$shared/$m.ply" "$tmp/out.ply" --json > "$tmp/s.json"
  man=$(grep -o '"manifold": [a-z]*' "$tmp/s.json" | sed -n 2p | sed 's/.*: //')
  printf "%-22s %6s %7.2f %8.2f %8.2f %8.2f %6.3f %6.3f %9.3f %9s %s\n" "$m" "$(get vertices 2)" "$(awk "BEGIN{print $e - $s}")" \
    "$(get min_angle_deg 2)" "$(get avg_min_angle_deg 2)" "$(get pct_min_angle_below_30 2)" "$(get q_min 2)" \
    "$(get q_avg 2)" "$(get hausdorff_pct_diag 1)" "$man" "$(get genus 1) -> $(get genus 2)"
done
rm -rf "$tmp"
