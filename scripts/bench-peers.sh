#!/usr/bin/env bash
# Measure the Python/OpenCV peers and rilievo's benches back to back on this
# machine, so ratios compare like with like (the machine is shared and noisy).
#
#   scripts/bench-peers.sh STEP...      # e.g. lab_l detail inflate
#
# PEERS points at the folder holding peer_pipeline.py (default ../shared/peers);
# the venv comes from scripts/peers-venv.sh. Peer JSON lines go to
# target/peers/peers.jsonl; criterion results to target/criterion.
set -euo pipefail
cd "$(dirname "$0")/.."
PEERS=${PEERS:-../shared/peers}
VENV=${VENV:-/tmp/rilievo-peers/venv}
[ -f "$PEERS/peer_pipeline.py" ] || { echo "no peer_pipeline.py in $PEERS (set PEERS=...)" >&2; exit 2; }
bash scripts/peers-venv.sh >/dev/null
mkdir -p target/peers
out=target/peers/peers.jsonl
declare -A BENCH=(
  [lab_l]="steps lab_lightness"
  [detail]="volume detail"
  [albedo]="volume albedo"
  [inflate]="volume inflate"
  [sfs]="sfs sfs"
  [blend]="relief blend"
  [stl]="mesh stl"
)
echo "load: $(uptime)"
for step in "$@"; do
  # The bench's own small size, so the ratios compare the same pixels:
  # lab_l, albedo, inflate, detail and sfs bench "1MP" at 1024x1024 (the sfs
  # race's peer energy is that size's), blend and stl at 1024x768.
  small=1024x1024
  case "$step" in blend|stl) small=1024x768 ;; esac
  for size in "$small" 5472x3648; do
    reps=3; [ "$size" = "$small" ] && reps=7
    case "$step" in sfs|inflate) [ "$size" = 5472x3648 ] && reps=1 ;; esac
    "$VENV/bin/python" "$PEERS/peer_pipeline.py" "$step" --size "$size" --reps "$reps" | tee -a "$out" \
      | "$VENV/bin/python" -c 'import json,sys; d=json.loads(sys.stdin.read().splitlines()[-1]); print("peer", d.get("step"), d.get("size"), d.get("best"), "median %.4f s" % d["median_s"])'
  done
  if [ -n "${BENCH[$step]:-}" ]; then
    read -r bench filter <<<"${BENCH[$step]}"
    cargo bench -q -p rilievo-nodes --bench "$bench" -- "$filter" 2>/dev/null \
      | grep -E "^$filter|time:" || true
  fi
done
echo "load: $(uptime)"
