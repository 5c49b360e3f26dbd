#!/usr/bin/env bash
# Part of `make bench` (bench/run.sh calls it; it runs alone too): decoding only what the views
# need, measured side by side in one run.
#   - a keyframe storyboard of a 60 s 3840×1920 H.264 recording with a 1 s GOP, one 1920×1080
#     view, against flat360 flattening every frame and against
#     `ffmpeg -skip_frame nokey -i … -vf v360=… -f null -`;
#   - a 1920×1080 MJPEG recording, one view with every = 10 against every = 1;
#   - four views end to end against decoding alone (ffmpeg -f null), on the 150-frame clip of
#     bench/run.sh.
# The media are made once with ffmpeg and kept under target/bench. Each time is the best of
# RUNS (default 3) runs, alternating sides.
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=target/release/flat360
W=target/bench
mkdir -p "$W"
RUNS=${RUNS:-3}
SECONDS_60=${STORYBOARD_SECONDS:-60}

[ -x "$BIN" ] || cargo build --release --quiet
[ -f "$W/frame.png" ] || "$BIN" synth -o "$W/frame.png" --size 3840x1920 --supersample 1
STORY="$W/story_${SECONDS_60}s.mp4"
[ -f "$STORY" ] || ffmpeg -v error -y -loop 1 -framerate 30 -i "$W/frame.png" \
  -vf "scroll=horizontal=0.003,format=yuv420p" -frames:v $((SECONDS_60 * 30)) \
  -c:v libx264 -preset veryfast -crf 23 -g 30 -keyint_min 30 -sc_threshold 0 "$STORY"
MJPEG="$W/mjpeg_1080.avi"
[ -f "$MJPEG" ] || ffmpeg -v error -y -loop 1 -framerate 30 -i "$W/frame.png" \
  -vf "scale=1920:1080,scroll=horizontal=0.003,format=yuvj420p" -frames:v 300 -c:v mjpeg -q:v 3 "$MJPEG"
[ -f "$W/e2e.mp4" ] || ffmpeg -v error -y -loop 1 -framerate 30 -i "$W/frame.png" -vf "scroll=horizontal=0.003,format=yuv420p" \
  -frames:v 150 -c:v libx264 -preset veryfast -crf 20 "$W/e2e.mp4"

view() { # name every-line
  cat > "$W/$1.toml" <<TOML
[[camera]]
name = "cam"
[[camera.view]]
name = "v"
size = [1920, 1080]
hfov = 90.0
interp = "bilinear"
$2
TOML
}
view key 'every = "keyframes"'
view all 'every = 1'
view every10 'every = 10'
if [ ! -f "$W/four.toml" ]; then
  {
    echo '[[camera]]'; echo 'name = "cam"'
    for az in 0 90 180 270; do
      printf '[[camera.view]]\nname = "v%s"\nazimuth = %s.0\nsize = [1920, 1080]\ninterp = "bilinear"\n' "$az" "$az"
    done
  } > "$W/four.toml"
fi

now() { date +%s.%N; }
wall() { local t0 t1; t0=$(now); "$@" >/dev/null 2>&1 </dev/null; t1=$(now); echo "$t0 $t1" | awk '{printf "%.3f", $2 - $1}'; }
best() { printf '%s\n' "$@" | sort -n | head -1; }
ratio() { echo "$1 $2" | awk '{ if ($2 > 0) printf "%.2f", $1 / $2; else print "n/a" }'; }
flat() { "$BIN" flatten "$1" --discard --config "$W/$2.toml" --camera cam -q --cache-dir "$W/cache"; }
V360="v360=input=e:output=flat:h_fov=90:v_fov=58.7155:w=1920:h=1080:interp=linear"
# Warm the table cache, as the daemon runs with it.
for c in key four; do "$BIN" flatten "$W/e2e.mp4" --discard --config "$W/$c.toml" --camera cam -q --cache-dir "$W/cache" --max-frames 1 >/dev/null 2>&1; done
"$BIN" flatten "$MJPEG" --discard --config "$W/all.toml" --camera cam -q --cache-dir "$W/cache" --max-frames 1 >/dev/null 2>&1

K=(); A=(); G=(); M10=(); M1=(); F4=(); DEC=()
for _ in $(seq "$RUNS"); do
  K+=("$(wall flat "$STORY" key)")
  G+=("$(wall ffmpeg -v error -skip_frame nokey -i "$STORY" -vf "$V360" -f null -)")
  M10+=("$(wall flat "$MJPEG" every10)")
  M1+=("$(wall flat "$MJPEG" all)")
  F4+=("$(wall flat "$W/e2e.mp4" four)")
  DEC+=("$(wall ffmpeg -v error -i "$W/e2e.mp4" -f null -)")
done
# Every frame of the long recording is slow: once is enough.
A+=("$(wall flat "$STORY" all)")
k=$(best "${K[@]}"); a=$(best "${A[@]}"); g=$(best "${G[@]}"); m10=$(best "${M10[@]}"); m1=$(best "${M1[@]}")
f4=$(best "${F4[@]}"); dec=$(best "${DEC[@]}")
echo
echo "CPU: $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2- | sed 's/^ //'), $(nproc) cores"
printf '%-52s %9s %9s %8s %8s\n' "decoding only what the views need (s, best of $RUNS)" flat360 other ratio target
printf '%-52s %9s %9s %8s %8s\n' "storyboard ${SECONDS_60}s 3840x1920, keyframes vs every frame" "$k" "$a" "$(ratio "$a" "$k")" ">= 15"
printf '%-52s %9s %9s %8s %8s\n' "storyboard, keyframes vs ffmpeg -skip_frame nokey v360" "$k" "$g" "$(ratio "$g" "$k")" ">= 1.5"
printf '%-52s %9s %9s %8s %8s\n' "MJPEG 1920x1080 300 frames, every = 10 vs every = 1" "$m10" "$m1" "$(ratio "$m1" "$m10")" ">= 6"
printf '%-52s %9s %9s %8s %8s\n' "4 views end to end vs decoding alone (150 frames)" "$f4" "$dec" "$(ratio "$f4" "$dec")" "<= 1.5"
