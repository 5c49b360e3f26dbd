#!/usr/bin/env bash
# A bounded soak/load run on loopback only: 8 cameras at once — 6 watched folders fed with new
# recordings and 2 live HTTP streams that drop and come back — for SOAK_SECONDS (default 180).
# Reports throughput, lag, drops, peak memory and whether memory grew, then verifies the ledger.
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=$PWD/target/release/flat360
SECS=${SOAK_SECONDS:-180}
W=$(mktemp -d /tmp/flat360-soak.XXXXXX)
trap 'kill $(jobs -p) 2>/dev/null || true' EXIT
"$BIN" synth -o "$W/room.png" --size 1920x960 --supersample 1 >/dev/null
for k in 1 2 3; do
  ffmpeg -v error -y -loop 1 -framerate 30 -i "$W/room.png" -vf "scroll=horizontal=0.00$k,format=yuv420p" \
    -frames:v 150 -c:v libx264 -preset veryfast "$W/clip$k.mp4"
done
cfg="$W/cameras.toml"
{
  echo "[daemon]"
  echo "ledger = \"$W/ledger.jsonl\""
  echo "output_dir = \"$W/out\""
  echo "cache_dir = \"$W/cache\""
  echo "settle_seconds = 1.0"
  echo "reconnect_min_seconds = 0.5"
  echo "reconnect_max_seconds = 2.0"
  echo "segment_seconds = 5"
  for c in 1 2 3 4 5 6; do
    mkdir -p "$W/in$c"
    printf '[[camera]]\nname = "folder%s"\nsource = { watch = "%s", pattern = "*.mp4" }\n' "$c" "$W/in$c"
    printf '[[camera.view]]\nname = "front"\nsize = [960, 540]\nevery = 10\noutput = "jpeg"\n'
    printf '[[camera.view]]\nname = "back"\nazimuth = 180.0\nsize = [640, 360]\noutput = "mkv"\n'
  done
  for s in 1 2; do
    printf '[[camera]]\nname = "stream%s"\nsource = { url = "http://127.0.0.1:%s/cam.ts", timeout_seconds = 3 }\n' "$s" $((18650 + s))
    printf '[[camera.view]]\nname = "front"\nsize = [960, 540]\noutput = "mp4"\n'
  done
} > "$cfg"
# Streams: each serves one client at a time and is restarted when it ends (a camera that drops).
for s in 1 2; do
  ( while true; do ffmpeg -v error -re -stream_loop 3 -i "$W/clip$s.mp4" -c copy -f mpegts -listen 1 "http://127.0.0.1:$((18650 + s))/cam.ts" </dev/null || true; sleep 1; done ) &
done
MALLOC_ARENA_MAX=${MALLOC_ARENA_MAX:-2} "$BIN" run --config "$cfg" >"$W/daemon.log" 2>&1 &
PID=$!
start=$(date +%s)
n=0
: > "$W/rss.txt"
while [ $(( $(date +%s) - start )) -lt "$SECS" ]; do
  n=$((n + 1))
  c=$(( (n % 6) + 1 ))
  cp "$W/clip$(( (n % 3) + 1 )).mp4" "$W/in$c/rec_$n.mp4.part" && ffmpeg -v error -y -i "$W/in$c/rec_$n.mp4.part" -c copy -metadata title="rec $n" -f mp4 "$W/in$c/rec_$n.mp4" && rm "$W/in$c/rec_$n.mp4.part"
  grep VmRSS /proc/$PID/status | awk '{print $2}' >> "$W/rss.txt"
  sleep 4
done
STATUS=$("$BIN" status --config "$cfg" 2>/dev/null || true)
kill -TERM $PID
wait $PID || true
peak=$(grep VmHWM /proc/self/status >/dev/null 2>&1; sort -n "$W/rss.txt" | tail -1)
first=$(sed -n '3p' "$W/rss.txt"); last=$(tail -1 "$W/rss.txt")
ledger="$W/ledger.jsonl"
frames=$(grep -c '"kind":"frame"' "$ledger" || true)
outputs=$(grep -c '"kind":"output"' "$ledger" || true)
processed=$(grep -c '"kind":"processed"' "$ledger" || true)
gaps=$(grep -c '"kind":"gap"' "$ledger" || true)
dropped=$(grep -o '"dropped":[0-9]*' "$ledger" | awk -F: '{s += $2} END {print s + 0}')
echo "soak: 8 cameras (6 folders, 2 streams) for ${SECS} s"
echo "  files dropped: $n, processed: $processed; stream gaps (drops and reconnections): $gaps"
echo "  frames decoded: $frames ($(echo "$frames $SECS" | awk '{printf "%.1f", $1 / $2}') per second); outputs: $outputs; frames dropped behind live streams: $dropped"
echo "  resident memory: peak $((peak / 1024)) MiB; early $((first / 1024)) MiB, at the end $((last / 1024)) MiB"
echo "  status just before stopping (lag = decoding to remapping of the last frame):"
echo "$STATUS" | sed 's/^/    /'
"$BIN" verify "$ledger" --skip-files | head -1
echo "  (work folder: $W)"
