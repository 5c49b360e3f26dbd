#!/usr/bin/env bash
# The report of a daemon's day (issue 15): a ledger of OUTPUTS (default 100,000) output
# records with their files, written by the hidden `ledger stress` verb (one fsync per output,
# so making it takes a few minutes), plus four flattened stills so that thumbnails are made;
# then `flat360 report` to PDF and to HTML, timed, with the sizes and page count. The limits:
# under a minute and under 50 MB. Reuses the ledger of an earlier run of the same size.
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=target/release/flat360
N=${OUTPUTS:-100000}
W=target/bench/report-$N
cargo build --release --quiet

if [ ! -f "$W/ledger.jsonl" ]; then
  rm -rf "$W" && mkdir -p "$W/out"
  echo "== writing a ledger of $N outputs (ledger stress)"
  "$BIN" ledger stress "$W/ledger.jsonl" --out "$W/out" --count "$N" >/dev/null
  "$BIN" synth -o "$W/fish.png" --projection fisheye --size 512x512 --supersample 1
  for az in 0 90 180 270; do
    "$BIN" flatten "$W/fish.png" -o "$W/out/view_$az.png" --projection fisheye --azimuth "$az" --elevation -30 \
      --size 640x360 --ledger "$W/ledger.jsonl"
  done
fi
echo "ledger: $W/ledger.jsonl ($(wc -l < "$W/ledger.jsonl") records)"

now() { date +%s.%N; }
for ext in pdf html; do
  rm -f "$W/day.$ext"
  t0=$(now)
  "$BIN" report "$W/ledger.jsonl" -o "$W/day.$ext" >/dev/null
  t1=$(now)
  secs=$(echo "$t0 $t1" | awk '{printf "%.1f", $2 - $1}')
  mb=$(stat -c %s "$W/day.$ext" | awk '{printf "%.1f", $1 / 1048576}')
  echo "report.$ext: ${secs} s, ${mb} MB"
done
echo "pages: $(pdfinfo "$W/day.pdf" | awk '/^Pages:/ {print $2}')"
echo "csv: $(stat -c %s "$W/day.csv" | awk '{printf "%.1f", $1 / 1048576}') MB"
