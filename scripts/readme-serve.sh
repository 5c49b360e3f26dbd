#!/usr/bin/env bash
# The README's picture of `flat360 serve` on a real sample (../shared/data): the overhead
# fisheye frame of a meeting room, its JPEG bits copied unchanged into a short MJPEG recording.
set -euo pipefail
BIN=${1:-target/release/flat360}
DATA=${DATA:-../shared/data}
W=target/readme-serve
rm -rf "$W" && mkdir -p "$W/watch"
ffmpeg -v error -y -loop 1 -framerate 5 -t 2 -i "$DATA/ceiling_fisheye_lunch.jpg" -c:v copy "$W/watch/lunch.avi"
cat > "$W/cameras.toml" <<TOML
[[camera]]
name = "meeting-room"
source = { watch = "$PWD/$W/watch", pattern = "*.avi" }
projection = "fisheye"
lens = "equidistant"
fov = 180
center = [1024.0, 1024.0]
radius = 1024.0
mount = "ceiling"

[[camera.view]]
name = "table"
azimuth = 0.0
elevation = -30.0
hfov = 90.0
size = [1280, 720]

[[camera.view]]
name = "window"
azimuth = 200.0
elevation = -25.0
hfov = 80.0
size = [1280, 720]
TOML
"$BIN" serve --config "$W/cameras.toml" --case "$W/case" --listen 127.0.0.1:0 > "$W/serve.out" &
PID=$!
trap 'kill $PID' EXIT
for _ in $(seq 50); do [ -s "$W/serve.out" ] && break; sleep 0.1; done
URL=$(head -1 "$W/serve.out" | sed 's/^flat360 serve: //')
node tests/browser/screenshot.js "$URL" meeting-room docs/img/serve_meeting_room.jpg
echo "docs/img/serve_meeting_room.jpg"
