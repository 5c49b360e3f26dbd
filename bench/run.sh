#!/usr/bin/env bash
# `make bench`: the reference job of SPEC §6 — a 3840×1920 equirect frame to a 1920×1080 flat
# view, hfov 90° — measured side by side in one run for flat360, FFmpeg's v360 (filter only,
# a looped raw frame) and OpenCV's remap (CV_16SC2 maps), then end to end on an H.264 file.
# Prints ms per frame and the ratios the speed issue asks for.
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=target/release/flat360
W=target/bench
mkdir -p "$W"
FRAMES=${FRAMES:-100}

cargo build --release --quiet --example remap_bench
if [ ! -x "$W/venv/bin/python" ]; then
  python3 -m venv "$W/venv"
  "$W/venv/bin/pip" install --quiet --disable-pip-version-check numpy opencv-python-headless
fi

# The reference frame: a rendered room, as raw YUV 4:2:0 for v360.
[ -f "$W/frame.png" ] || "$BIN" synth -o "$W/frame.png" --size 3840x1920 --supersample 1
[ -f "$W/frame.yuv" ] || ffmpeg -v error -y -i "$W/frame.png" -pix_fmt yuv420p -f rawvideo "$W/frame.yuv"

now() { date +%s.%N; }
ff_time() { # filter, threads, frames
  local t0 t1
  t0=$(now)
  ffmpeg -v error -threads 1 -filter_threads "$2" -f rawvideo -pix_fmt yuv420p -s 3840x1920 -stream_loop $(($3 - 1)) \
    -i "$W/frame.yuv" -vf "$1" -f null - </dev/null
  t1=$(now)
  echo "$t0 $t1" | awk '{print ($2 - $1) * 1000}'
}
V360="v360=input=e:output=flat:h_fov=90:v_fov=58.7155:w=1920:h=1080"
declare -A R
for th in 1 2; do
  base=$(ff_time null "$th" "$FRAMES")
  for interp in linear cubic lanczos; do
    t=$(ff_time "$V360:interp=$interp" "$th" "$FRAMES")
    R[v360_${interp}_t$th]=$(echo "$t $base $FRAMES" | awk '{printf "%.3f", ($1 - $2) / $3}')
  done
done
# v360's table build: one frame minus the per-frame cost.
one=$(ff_time "$V360:interp=linear" 1 1); none=$(ff_time null 1 1)
R[v360_init]=$(echo "$one $none ${R[v360_linear_t1]}" | awk '{printf "%.1f", $1 - $2 - $3}')
R[opencv_remap_bilinear_t1]=$("$W/venv/bin/python" bench/opencv_remap.py 50 | awk '{print $2}')
while read -r k v _; do R[$k]=$v; done < <(target/release/examples/remap_bench 50)

ratio() { echo "$1 $2" | awk '{ if ($2 > 0) printf "%.2f", $1 / $2; else print "n/a" }'; }
echo
echo "CPU: $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2- | sed 's/^ //'), $(nproc) cores"
echo
printf '%-34s %10s %10s %8s\n' "reference job (ms per frame)" flat360 anchor ratio
for th in 1 2; do
  printf '%-34s %10s %10s %8s\n' "bilinear vs v360, $th thread(s)" "${R[remap_bilinear_t$th]}" "${R[v360_linear_t$th]}" "$(ratio "${R[remap_bilinear_t$th]}" "${R[v360_linear_t$th]}")"
  printf '%-34s %10s %10s %8s\n' "bicubic vs v360 cubic, $th" "${R[remap_bicubic_t$th]}" "${R[v360_cubic_t$th]}" "$(ratio "${R[remap_bicubic_t$th]}" "${R[v360_cubic_t$th]}")"
  printf '%-34s %10s %10s %8s\n' "lanczos3 vs v360 lanczos, $th" "${R[remap_lanczos3_t$th]}" "${R[v360_lanczos_t$th]}" "$(ratio "${R[remap_lanczos3_t$th]}" "${R[v360_lanczos_t$th]}")"
done
printf '%-34s %10s %10s %8s\n' "bilinear vs OpenCV remap, 1" "${R[remap_bilinear_t1]}" "${R[opencv_remap_bilinear_t1]}" "$(ratio "${R[remap_bilinear_t1]}" "${R[opencv_remap_bilinear_t1]}")"
printf '%-34s %10s %10s %8s\n' "table build (ms), 2 threads" "${R[table_build_t2]}" "${R[v360_init]}" "$(ratio "${R[table_build_t2]}" "${R[v360_init]}")"
printf '%-34s %10s %10s %8s\n' "table build (ms), 1 thread" "${R[table_build_t1]}" "${R[v360_init]}" "$(ratio "${R[table_build_t1]}" "${R[v360_init]}")"
printf '%-34s %10s %10s\n' "table bytes per pixel, bilinear" "${R[table_bytes_per_pixel_bilinear]}" "24"
printf '%-34s %10s %10s\n' "table bytes per pixel, bicubic" "${R[table_bytes_per_pixel_bicubic]}" "96"
for th in 1 2; do
  printf '%-34s %10s %10s %8s\n' "4 views vs 4 x 1 view, $th" "${R[remap_4views_bilinear_t$th]}" "$(echo "${R[remap_same_1view_bilinear_t$th]}" | awk '{printf "%.3f", 4 * $1}')" "$(ratio "${R[remap_4views_bilinear_t$th]}" "$(echo "${R[remap_same_1view_bilinear_t$th]}" | awk '{print 4 * $1}')")"
done

for th in 1 2; do
  printf '%-34s %10s %10s %8s\n' "fresh frames: 4 views vs 4 x 1, $th" "${R[remap_fresh_4views_bilinear_t$th]}" "$(echo "${R[remap_fresh_1view_bilinear_t$th]}" | awk '{printf "%.3f", 4 * $1}')" "$(ratio "${R[remap_fresh_4views_bilinear_t$th]}" "$(echo "${R[remap_fresh_1view_bilinear_t$th]}" | awk '{print 4 * $1}')")"
done

# End to end on a 3840×1920 H.264 file: wall time of flatten --discard vs ffmpeg -f null.
[ -f "$W/e2e.mp4" ] || ffmpeg -v error -y -loop 1 -framerate 30 -i "$W/frame.png" -vf "scroll=horizontal=0.003,format=yuv420p" \
  -frames:v 150 -c:v libx264 -preset veryfast -crf 20 "$W/e2e.mp4"
cat > "$W/four.toml" <<TOML
[[camera]]
name = "cam"
[[camera.view]]
name = "a"
azimuth = 0.0
size = [1920, 1080]
interp = "bilinear"
[[camera.view]]
name = "b"
azimuth = 90.0
size = [1920, 1080]
interp = "bilinear"
[[camera.view]]
name = "c"
azimuth = 180.0
size = [1920, 1080]
interp = "bilinear"
[[camera.view]]
name = "d"
azimuth = 270.0
size = [1920, 1080]
interp = "bilinear"
TOML
wall() { local t0 t1; t0=$(now); "$@" >/dev/null 2>&1 </dev/null; t1=$(now); echo "$t0 $t1" | awk '{printf "%.2f", $2 - $1}'; }
# Warm the table cache, as the daemon runs with it.
"$BIN" flatten "$W/e2e.mp4" --discard --size 1920x1080 --interp bilinear -q --cache-dir "$W/cache" --max-frames 1 >/dev/null 2>&1
"$BIN" flatten "$W/e2e.mp4" --discard --size 1920x1080 --interp bicubic -q --cache-dir "$W/cache" --max-frames 1 >/dev/null 2>&1
"$BIN" flatten "$W/e2e.mp4" --discard --config "$W/four.toml" --camera cam -q --cache-dir "$W/cache" --max-frames 1 >/dev/null 2>&1
# Each pair alternates five times and keeps each side's best time: on a shared machine the
# best of five is the least disturbed by other load, for both sides alike.
best() { printf '%s\n' "$@" | sort -n | head -1; }
F1=(); G1=(); F2=(); G2=(); F4=(); G4=(); DEC=()
for _ in 1 2 3 4 5; do
  F1+=("$(wall "$BIN" flatten "$W/e2e.mp4" --discard --size 1920x1080 --interp bilinear -q --cache-dir "$W/cache")")
  G1+=("$(wall ffmpeg -v error -i "$W/e2e.mp4" -vf "$V360:interp=linear" -f null -)")
  F2+=("$(wall "$BIN" flatten "$W/e2e.mp4" --discard --size 1920x1080 --interp bicubic -q --cache-dir "$W/cache")")
  G2+=("$(wall ffmpeg -v error -i "$W/e2e.mp4" -vf "$V360:interp=cubic" -f null -)")
  F4+=("$(wall "$BIN" flatten "$W/e2e.mp4" --discard --config "$W/four.toml" --camera cam -q --cache-dir "$W/cache")")
  G4+=("$(wall ffmpeg -v error -i "$W/e2e.mp4" -filter_complex "split=4[a][b][c][d];[a]$V360:yaw=0:interp=linear[o1];[b]$V360:yaw=90:interp=linear[o2];[c]$V360:yaw=180:interp=linear[o3];[d]$V360:yaw=-90:interp=linear[o4]" -map "[o1]" -f null - -map "[o2]" -f null - -map "[o3]" -f null - -map "[o4]" -f null -)")
  DEC+=("$(wall ffmpeg -v error -i "$W/e2e.mp4" -f null -)")
done
f1=$(best "${F1[@]}"); g1=$(best "${G1[@]}"); f2=$(best "${F2[@]}"); g2=$(best "${G2[@]}")
f4=$(best "${F4[@]}"); g4=$(best "${G4[@]}"); dec=$(best "${DEC[@]}")
echo
printf '%-34s %10s %10s %8s\n' "end to end, 150 frames, best of 5 (s)" flat360 ffmpeg "ffmpeg/flat360"
printf '%-34s %10s %10s %8s\n' "1 bilinear view" "$f1" "$g1" "$(ratio "$g1" "$f1")"
printf '%-34s %10s %10s %8s\n' "1 bicubic view" "$f2" "$g2" "$(ratio "$g2" "$f2")"
printf '%-34s %10s %10s %8s\n' "4 bilinear views" "$f4" "$g4" "$(ratio "$g4" "$f4")"
printf '%-34s %10s\n' "decode alone (ffmpeg -f null)" "$dec"

# Decoding only what the views need (storyboards, every = N) and the four-view ratio.
bash bench/decode.sh

# The examiner's workstation over HTTP (bench/serve.sh).
bash bench/serve.sh

# Two cluster instances on a core each against one (bench/cluster.sh).
bash bench/cluster.sh
