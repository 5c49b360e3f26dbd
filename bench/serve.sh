#!/usr/bin/env bash
# `make bench`, serve part: `flat360 serve` over HTTP on a 3840×1920 H.264 recording with a
# 2 s GOP (30 fps, keyframe every 60 frames, 10 s): a changed view of a decoded frame
# (1280×720 bicubic, table built), the drag preview, a seek with its first view. Percentiles.
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=target/release/flat360
W=target/bench/serve
mkdir -p "$W/watch" "$W/case"
cargo build --release --quiet --example serve_bench
[ -f "$W/frame.png" ] || "$BIN" synth -o "$W/frame.png" --size 3840x1920 --supersample 1
if [ ! -f "$W/watch/room-4k.mp4" ]; then
  ffmpeg -v error -y -loop 1 -i "$W/frame.png" -f lavfi -i color=red:s=96x96 \
    -filter_complex "[0][1]overlay=x='100+n*9':y=300" -frames:v 300 -r 30 \
    -c:v libx264 -preset veryfast -g 60 -keyint_min 60 -sc_threshold 0 -pix_fmt yuv420p "$W/watch/room-4k.mp4"
fi
cat > "$W/cameras.toml" <<TOML
[daemon]
ledger = "$PWD/$W/ledger.jsonl"
output_dir = "$PWD/$W/out"

[[camera]]
name = "room"
source = { watch = "$PWD/$W/watch", pattern = "*.mp4" }
projection = "equirect"
TOML
target/release/examples/serve_bench "$BIN" "$W/cameras.toml" "$W/case" room "${ROUNDS:-40}"
