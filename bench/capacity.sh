#!/usr/bin/env bash
# `make capacity` (not part of `make test`): how many simulated live cameras one machine holds
# with one `flat360 run` daemon, against one `ffmpeg … split=2,v360` process per camera, in
# the same run. Each camera is an RTSP session (over TCP) of one loopback GStreamer server
# (scripts/rtsp_server.py --sessions) playing a pre-encoded 3840×1920 15 fps H.264 file with a
# 2 s GOP as it is coded; each camera has two 1920×1080 views. Prints the largest N each holds
# for HOLD_SECONDS with no dropped frame and lag p99 ≤ 1 s, the ratio and CPU per camera-frame
# (bench/capacity.py says how each is measured).
#
# Environment: HOLD_SECONDS (default 60), WARMUP_SECONDS (10), MAX_N (16), BITRATE (8M, of the
# camera's stream), ONLY=flat360|ffmpeg (one side), KEEP_GOING=1 (failing trials run their whole
# hold, for CPU figures on a loaded machine). A short check: HOLD_SECONDS=10 MAX_N=2.
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=target/release/flat360
W=target/bench/capacity
mkdir -p "$W"
HOLD=${HOLD_SECONDS:-60}
WARM=${WARMUP_SECONDS:-10}
BITRATE=${BITRATE:-8M}

[ -x "$BIN" ] || cargo build --release --quiet
[ -f target/bench/frame.png ] || "$BIN" synth -o target/bench/frame.png --size 3840x1920 --supersample 1
# Ten seconds of a camera, coded once (main profile, no B-frames, a keyframe every 2 s, a
# constant bit rate, sensor-like noise so the bits are spent as on a real scene), then copied
# end to end — no re-encoding — into a recording long enough for a whole trial.
CLIP="$W/cam_10s_${BITRATE}.mp4"
[ -f "$CLIP" ] || ffmpeg -v error -y -loop 1 -framerate 15 -i target/bench/frame.png \
  -vf "scroll=horizontal=0.002,noise=alls=6:allf=t,format=yuv420p" -frames:v 150 -r 15 \
  -c:v libx264 -preset veryfast -profile:v main -bf 0 -g 30 -keyint_min 30 -sc_threshold 0 \
  -b:v "$BITRATE" -maxrate "$BITRATE" -bufsize 16M "$CLIP"
LEN=$(awk -v w="$WARM" -v h="$HOLD" 'BEGIN { printf "%d", w + h + 40 }')
LONG="$W/cam_${LEN}s_${BITRATE}.mp4"
[ -f "$LONG" ] || ffmpeg -v error -y -stream_loop $((LEN / 10)) -i "$CLIP" -c copy -t "$LEN" "$LONG"
# The tables of the two views, built once before the trials (the daemon finds them on disk).
cat > "$W/warm.toml" <<TOML
[[camera]]
name = "cam"
[[camera.view]]
name = "front"
hfov = 90.0
size = [1920, 1080]
interp = "bilinear"
[[camera.view]]
name = "back"
azimuth = 180.0
hfov = 90.0
size = [1920, 1080]
interp = "bilinear"
TOML
"$BIN" flatten "$CLIP" --discard --config "$W/warm.toml" --camera cam -q --cache-dir "$W/cache" --max-frames 1 >/dev/null
exec /usr/bin/python3 bench/capacity.py "$BIN" "$(realpath "$LONG")" "$(realpath "$W")"
