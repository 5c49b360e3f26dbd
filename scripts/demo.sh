#!/usr/bin/env bash
# The demo: render a synthetic ceiling-fisheye room and an equirectangular room with the
# project's own renderer, flatten them into the views of config/demo.toml, and say where the
# results are.
set -euo pipefail
BIN=${1:-target/release/flat360}
OUT=${2:-demo-out}
mkdir -p "$OUT/samples" "$OUT/views"

echo "== rendering samples with 'flat360 synth'"
"$BIN" synth -o "$OUT/samples/ceiling_fisheye.png" --projection fisheye --lens equidistant --fov 180 \
  --size 1024x1024 --camera-height 280 --scene-json "$OUT/samples/ceiling_fisheye.json"
"$BIN" synth -o "$OUT/samples/equirect.png" --size 2048x1024 --camera-height 150 --tripod-spacing 60 \
  --scene-json "$OUT/samples/equirect.json"

echo "== flattening every view of each configured camera"
"$BIN" flatten "$OUT/samples/ceiling_fisheye.png" --config config/demo.toml --camera demo-ceiling \
  --out "$OUT/views/demo-ceiling"
"$BIN" flatten "$OUT/samples/equirect.png" --config config/demo.toml --camera demo-equirect \
  --out "$OUT/views/demo-equirect"

echo
echo "samples: $(ls "$OUT"/samples/*.png | tr '\n' ' ')"
for d in "$OUT"/views/*; do
  echo "views of $(basename "$d"): $(ls "$d" | tr '\n' ' ')"
done
echo "(open the PNGs under $OUT/ to look at them)"
