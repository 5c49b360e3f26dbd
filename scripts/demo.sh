#!/usr/bin/env bash
# The demo: render a synthetic ceiling-fisheye room and an equirectangular room with
# `flat360 synth`, turn each into a short rotating recording with ffmpeg, drop them into the
# recorder folders of config/demo.toml, run the daemon once over them, verify the ledger,
# write its report (PDF and HTML) and say where everything is.
set -euo pipefail
BIN=${1:-target/release/flat360}
OUT=${2:-demo-out}
rm -rf "$OUT"
mkdir -p "$OUT/samples" "$OUT/recorder/ceiling" "$OUT/recorder/theta"

echo "== rendering samples with 'flat360 synth'"
"$BIN" synth -o "$OUT/samples/ceiling_fisheye.png" --projection fisheye --lens equidistant --fov 180 \
  --size 1024x1024 --camera-height 280 --scene-json "$OUT/samples/ceiling_fisheye.json"
"$BIN" synth -o "$OUT/samples/equirect.png" --size 2048x1024 --camera-height 150 --tripod-spacing 60 \
  --scene-json "$OUT/samples/equirect.json"

echo "== making two 2-second recordings with ffmpeg"
ffmpeg -v error -y -loop 1 -framerate 30 -i "$OUT/samples/ceiling_fisheye.png" \
  -vf "rotate=PI*t/8,format=yuv420p" -frames:v 60 -c:v libx264 -preset veryfast "$OUT/recorder/ceiling/lobby_0001.mp4"
ffmpeg -v error -y -loop 1 -framerate 30 -i "$OUT/samples/equirect.png" \
  -vf "scroll=horizontal=0.004,format=yuv420p" -frames:v 60 -c:v libx264 -preset veryfast "$OUT/recorder/theta/site_0001.mp4"

echo "== flat360 run --config config/demo.toml --once"
"$BIN" run --config config/demo.toml --once 2>&1 | sed 's/^/   /'

echo
echo "== flat360 verify $OUT/ledger.jsonl --reproduce"
"$BIN" verify "$OUT/ledger.jsonl" --reproduce
echo
echo "== flat360 report $OUT/ledger.jsonl -o $OUT/report.pdf (and .html)"
"$BIN" report "$OUT/ledger.jsonl" -o "$OUT/report.pdf" --title "flat360 demo: two recordings" --case-number DEMO-1 \
  --examiner "flat360 make demo" | sed 's/^/   /'
"$BIN" report "$OUT/ledger.jsonl" -o "$OUT/report.html" --title "flat360 demo: two recordings" --case-number DEMO-1 \
  --examiner "flat360 make demo" >/dev/null
echo
echo "samples:  $OUT/samples/ (the rendered frames) and $OUT/recorder/ (the recordings)"
for d in "$OUT"/views/*/*; do
  echo "views:    $d/ ($(ls "$d" | wc -l) files)"
done
echo "ledger:   $OUT/ledger.jsonl ($(wc -l < "$OUT/ledger.jsonl") records)"
echo "report:   $OUT/report.pdf, $OUT/report.html (every file in $OUT/report.csv)"
echo "(open the PNGs under $OUT/views/ to look at them)"
