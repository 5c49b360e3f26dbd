#!/usr/bin/env bash
# The hostile soak (`make soak`), on loopback only, for SOAK_SECONDS (default 1800): 9 cameras
# at once — 6 watched folders fed with new recordings mixed with junk (random bytes, cut
# recordings, empty files, text, names with '%' and bytes that are not UTF-8), 2 live HTTP
# streams that die and come back, and 1 camera that drips a byte every half second and never
# sends a frame — while the disk holding the outputs and the ledger (a tmpfs, so it runs as
# root) fills up for a minute every SOAK_FILL_EVERY seconds and frees again, and retention
# deletes old outputs.
#
# Passes when: every good recording was flattened (none set aside), every junk file was set
# aside, resident memory and open files did not grow after warm-up, and the ledger verifies
# (files included). Prints the figures either way; exits non-zero on a failed condition.
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=$PWD/target/release/flat360
SECS=${SOAK_SECONDS:-1800}
FILL_EVERY=${SOAK_FILL_EVERY:-300}
W=$(mktemp -d /tmp/flat360-soak.XXXXXX)
D=$W/disk
mkdir -p "$D"
mount -t tmpfs -o size=${SOAK_DISK:-1536m} flat360-soak "$D"
cleanup() {
  for j in $(jobs -p); do pkill -TERM -P "$j" 2>/dev/null || true; kill "$j" 2>/dev/null || true; done
  sleep 1
  umount -l "$D" 2>/dev/null || true
}
trap cleanup EXIT
"$BIN" synth -o "$W/room.png" --size 1920x960 --supersample 1 >/dev/null
for k in 1 2 3; do
  ffmpeg -v error -y -loop 1 -framerate 30 -i "$W/room.png" -vf "scroll=horizontal=0.00$k,format=yuv420p" \
    -frames:v 150 -c:v libx264 -preset veryfast "$W/clip$k.mp4"
done
cfg="$W/cameras.toml"
{
  echo "[daemon]"
  echo "ledger = \"$D/ledger.jsonl\""
  echo "output_dir = \"$D/out\""
  echo "cache_dir = \"$W/cache\""
  echo "settle_seconds = 1.0"
  echo "reconnect_min_seconds = 0.5"
  echo "reconnect_max_seconds = 2.0"
  echo "segment_seconds = 5"
  echo "retention_days = 0.004"
  for c in 1 2 3 4 5 6; do
    mkdir -p "$W/in$c"
    printf '[[camera]]\nname = "folder%s"\nsource = { watch = "%s", pattern = "*.mp4" }\n' "$c" "$W/in$c"
    printf '[[camera.view]]\nname = "front"\nsize = [960, 540]\nevery = 10\noutput = "jpeg"\n'
    printf '[[camera.view]]\nname = "back"\nazimuth = 180.0\nsize = [640, 360]\nevery = 2\noutput = "mp4"\n'
  done
  for s in 1 2; do
    printf '[[camera]]\nname = "stream%s"\nsource = { url = "http://127.0.0.1:%s/cam.ts", timeout_seconds = 3 }\n' "$s" $((18650 + s))
    printf '[[camera.view]]\nname = "front"\nsize = [960, 540]\noutput = "mp4"\n'
  done
  printf '[[camera]]\nname = "drip"\nsource = { url = "http://127.0.0.1:18660/cam.ts", timeout_seconds = 3 }\n'
  printf '[[camera.view]]\nname = "front"\nsize = [320, 180]\n'
} > "$cfg"
"$BIN" check-config "$cfg" >/dev/null
# Streams: each serves one client at a time and is restarted when it ends (a camera that dies).
for s in 1 2; do
  ( while true; do ffmpeg -v error -re -stream_loop 3 -i "$W/clip$s.mp4" -c copy -f mpegts -listen 1 "http://127.0.0.1:$((18650 + s))/cam.ts" </dev/null >>"$W/streams.log" 2>&1 || true; sleep 1; done ) &
done
# The drip camera: answers, then one byte every half second, never a frame.
python3 - >/dev/null 2>&1 <<'EOF' &
import socket, threading, time
srv = socket.socket(); srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
srv.bind(("127.0.0.1", 18660)); srv.listen(16)
def drip(c):
    try:
        c.recv(4096); c.sendall(b"HTTP/1.1 200 OK\r\nContent-Type: video/mp2t\r\n\r\n")
        while True:
            c.sendall(b"\x47"); time.sleep(0.5)
    except OSError:
        pass
while True:
    c, _ = srv.accept(); threading.Thread(target=drip, args=(c,), daemon=True).start()
EOF
MALLOC_ARENA_MAX=${MALLOC_ARENA_MAX:-2} "$BIN" run --config "$cfg" >"$W/daemon.log" 2>&1 &
PID=$!
# The disk fills for a minute every FILL_EVERY seconds (leaving 2 MB), then frees.
( sleep 120; while true; do
    python3 -c "
import os
p='$D/ballast'; f=open(p,'wb'); n=0
try:
    while True: f.write(b'\0'*(1<<20)); f.flush(); n+=1<<20
except OSError: pass
f.truncate(max(0,n-(2<<20)))"
    echo "$(date +%s) full" >> "$W/fills.txt"; sleep 60; rm -f "$D/ballast"; echo "$(date +%s) freed" >> "$W/fills.txt"
    sleep "$FILL_EVERY"; done ) &
start=$(date +%s)
n=0 good=0 junk=0
: > "$W/samples.txt"
: > "$W/good.txt"
: > "$W/junk.txt"
while [ $(( $(date +%s) - start )) -lt "$SECS" ]; do
  n=$((n + 1))
  c=$(( (n % 6) + 1 ))
  case $(( n % 5 )) in
    0) # junk: random bytes, a cut recording, an empty file, text — some with hostile names
      case $(( (n / 5) % 4 )) in
        0) name="junk $n 50%.mp4"; head -c 200000 /dev/urandom > "$W/in$c/.$n.part" ;;
        1) name=$(printf 'cut_%d_\xff.mp4' "$n"); head -c $(( $(stat -c %s "$W/clip1.mp4") / 2 - n )) "$W/clip1.mp4" > "$W/in$c/.$n.part" ;;
        2) name="empty_$n.mp4"; : > "$W/in$c/.$n.part" ;;
        3) name="notes_%06d_$n.mp4"; echo "not a video $n" > "$W/in$c/.$n.part" ;;
      esac
      mv "$W/in$c/.$n.part" "$W/in$c/$name"
      [ -s "$W/in$c/$name" ] && { junk=$((junk + 1)); printf '%s\n' "$W/in$c/$name" >> "$W/junk.txt"; } ;;
    *) # a good recording, written under a temporary name and renamed when complete
      name="rec $n %d.mp4"
      ffmpeg -v error -y -i "$W/clip$(( (n % 3) + 1 )).mp4" -c copy -metadata title="rec $n" -f mp4 "$W/in$c/.$n.part"
      mv "$W/in$c/.$n.part" "$W/in$c/$name"
      good=$((good + 1)); printf '%s\n' "$W/in$c/$name" >> "$W/good.txt" ;;
  esac
  rss=$(awk '/VmRSS/{print $2}' /proc/$PID/status)
  fds=$(ls /proc/$PID/fd | wc -l)
  echo "$(( $(date +%s) - start )) $rss $fds" >> "$W/samples.txt"
  sleep ${SOAK_PACE:-6}
done
rm -f "$D/ballast"
# Let the daemon finish what it was given (paused work resumes within a minute of space).
drained=no
for _ in $(seq 1 150); do
  done_n=$(grep -c '"kind":"processed"' "$D/ledger.jsonl" || true)
  failed_n=$(grep -c '"kind":"failed"' "$D/ledger.jsonl" || true)
  if [ "$done_n" -ge "$good" ] && [ "$failed_n" -ge "$junk" ]; then drained=yes; break; fi
  sleep 2
done
STATUS=$("$BIN" status --config "$cfg" 2>/dev/null || true)
kill -TERM $PID
wait $PID || true
ledger="$D/ledger.jsonl"
cp "$ledger" "$W/ledger.jsonl"   # kept after the disk is unmounted
count() { grep -c "\"kind\":\"$1\"" "$ledger" || true; }
processed=$(count processed); failed=$(count failed); gaps=$(count gap); retired=$(count retired)
interrupted=$(count interrupted)
paused=$(grep -c "no space left; paused" "$W/daemon.log" || true)
fills=$(grep -c full "$W/fills.txt" 2>/dev/null || true)
# Memory and open files after warm-up: the first quarter against the last.
q=$(( $(wc -l < "$W/samples.txt") / 4 ))
early_rss=$(sed -n "$((q + 1)),$((2 * q))p" "$W/samples.txt" | awk '{print $2}' | sort -n | tail -1)
late_rss=$(tail -n "$q" "$W/samples.txt" | awk '{print $2}' | sort -n | tail -1)
early_fds=$(sed -n "$((q + 1)),$((2 * q))p" "$W/samples.txt" | awk '{print $3}' | sort -n | tail -1)
late_fds=$(tail -n "$q" "$W/samples.txt" | awk '{print $3}' | sort -n | tail -1)
peak_rss=$(awk '{print $2}' "$W/samples.txt" | sort -n | tail -1)
echo "soak: 9 cameras (6 folders, 2 streams that die and return, 1 drip) for ${SECS} s; disk filled ${fills} times"
echo "  good recordings dropped: $good, processed: $processed (drained: $drained); junk files: $junk, set aside: $failed"
echo "  pauses on a full disk: $paused; interrupted records: $interrupted; stream gaps: $gaps; retention passes: $retired"
echo "  resident memory: peak $((peak_rss / 1024)) MiB; max in the second quarter $((early_rss / 1024)) MiB, in the last $((late_rss / 1024)) MiB"
echo "  open files: max in the second quarter $early_fds, in the last $late_fds"
echo "  status just before stopping:"
echo "$STATUS" | sed 's/^/    /'
ok=yes
verify_out=$("$BIN" verify "$ledger" 2>&1) || ok=no
echo "  $verify_out" | head -3
if ! python3 scripts/verify_ledger.py "$ledger" >/dev/null 2>&1; then echo "  verify_ledger.py FAILED"; ok=no; fi
[ "$processed" -ge "$good" ] || { echo "  FAILED: $((good - processed)) good recordings not flattened"; ok=no; }
[ "$failed" -eq "$junk" ] || { echo "  FAILED: $failed set aside for $junk junk files"; ok=no; }
# Growth: more than 15 % (and 40 MiB) of resident memory, or 16 open files, after warm-up.
if [ $(( late_rss - early_rss )) -gt $(( early_rss * 15 / 100 + 40960 )) ]; then echo "  FAILED: memory grew"; ok=no; fi
if [ $(( late_fds - early_fds )) -gt 16 ]; then echo "  FAILED: open files grew"; ok=no; fi
echo "  (work folder: $W, with a copy of the ledger; the disk is unmounted at exit)"
[ "$ok" = yes ]
