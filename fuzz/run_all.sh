#!/usr/bin/env bash
# Runs every fuzz target for SECONDS (default 600) one after the other, at low
# priority, and prints one summary line per target. Usage: fuzz/run_all.sh [SECONDS]
set -uo pipefail
cd "$(dirname "$0")"
secs="${1:-600}"
for t in photo npz pkl obj bvh safetensors resample; do
  mkdir -p "corpus-work/$t"
  log="corpus-work/$t.log"
  nice -n 19 cargo +nightly fuzz run "$t" "corpus-work/$t" "corpus/$t" -- \
    -max_total_time="$secs" -rss_limit_mb=2048 -max_len=65536 -timeout=20 -print_final_stats=1 >"$log" 2>&1
  rc=$?
  runs=$(grep -o 'Done [0-9]* runs in [0-9]* second' "$log" | tail -1)
  crashes=$(ls "artifacts/$t" 2>/dev/null | wc -l)
  echo "$t rc=$rc ${runs:-no summary} artifacts=$crashes"
done
