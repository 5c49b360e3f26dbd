#!/usr/bin/env bash
# `make bench-cluster` (and the last part of `make bench`): an archive backlog flattened by one
# cluster instance limited to one core, then by two instances each limited to its own core,
# through a real nats-server on loopback (scripts/install-deps.sh installs it). Prints both wall
# times and their ratio against the target of issue #19 (two instances ≥ 1.8× as fast as one).
#
# The backlog: FILES (default 16) 1920×960 H.264 recordings of FRAMES (default 90) frames,
# different bytes each (other container metadata), made once with ffmpeg under target/bench.
# Each instance runs `taskset -c CORE flat360 --threads 1 run --once`: it takes jobs until the
# queue is empty and exits. Views: a 960×540 H.264 video and a 960×540 still every 30 frames.
# The remap tables are built once beforehand (a warm-up run), so neither side builds them.
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=${BIN:-target/release/flat360}
W=target/bench
FILES=${FILES:-16}
FRAMES=${FRAMES:-90}
mkdir -p "$W"
[ -x "$BIN" ] || cargo build --release --quiet
command -v nats-server >/dev/null || { echo "bench/cluster.sh: nats-server not found (run scripts/install-deps.sh)" >&2; exit 1; }
command -v taskset >/dev/null || { echo "bench/cluster.sh: taskset not found (util-linux)" >&2; exit 1; }
if [ "$(nproc)" -lt 2 ]; then
  echo "bench/cluster.sh: needs 2 cores (has $(nproc)); skipped"
  exit 0
fi

BACKLOG="$W/cluster-backlog-${FILES}x${FRAMES}"
if [ ! -f "$BACKLOG/.complete" ]; then
  rm -rf "$BACKLOG" && mkdir -p "$BACKLOG"
  [ -f "$W/cluster-frame.png" ] || "$BIN" synth -o "$W/cluster-frame.png" --size 1920x960 --supersample 1 >/dev/null
  ffmpeg -v error -y -loop 1 -framerate 30 -i "$W/cluster-frame.png" -vf "scroll=horizontal=0.004,format=yuv420p" \
    -frames:v "$FRAMES" -c:v libx264 -preset veryfast -crf 22 -g 30 "$W/cluster-base.mp4"
  for k in $(seq -w 1 "$FILES"); do
    ffmpeg -v error -y -i "$W/cluster-base.mp4" -c copy -metadata "title=take $k" "$BACKLOG/rec$k.mp4"
  done
  touch "$BACKLOG/.complete"
fi

RUN=$(mktemp -d "${TMPDIR:-/tmp}/flat360-bench-cluster.XXXXXX")
PORT=$(python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
mkdir -p "$RUN/nats"
nats-server -js -a 127.0.0.1 -p "$PORT" -sd "$RUN/nats" >"$RUN/nats.log" 2>&1 &
NATS=$!
trap 'kill "$NATS" 2>/dev/null; wait "$NATS" 2>/dev/null; rm -rf "$RUN"' EXIT
for _ in $(seq 100); do
  (echo >"/dev/tcp/127.0.0.1/$PORT") 2>/dev/null && break
  sleep 0.1
done

# config NAME INSTANCE WATCH: one instance's configuration.
config() {
  local dir="$RUN/$1"
  mkdir -p "$dir"
  cat >"$dir/$2.toml" <<TOML
[daemon]
output_dir = "$dir/out"
cache_dir = "$RUN/cache"
settle_seconds = 0.2
poll_seconds = 0.2
[cluster]
nats = "nats://127.0.0.1:$PORT"
name = "$1"
instance = "$2"
ledger_dir = "$dir/ledger"
ack_wait_seconds = 30
[[camera]]
name = "archive"
source = { watch = "$3", pattern = "*.mp4" }
[[camera.view]]
name = "front"
size = [960, 540]
output = "mkv"
[[camera.view]]
name = "back"
azimuth = 180.0
size = [960, 540]
every = 30
TOML
  echo "$dir/$2.toml"
}

now() { date +%s.%N; }
# instances NAME CORE...: one instance per core, each on its core with one thread, all on the
# backlog; prints the wall time until every one has exited (the queue empty).
instances() {
  local name=$1 t0 t1 pids=() k=0
  shift
  t0=$(now)
  for core in "$@"; do
    k=$((k + 1))
    cfg=$(config "$name" "i$k" "$BACKLOG")
    # `times` in the subshell: the CPU time its instance used (user, system).
    (
      taskset -c "$core" "$BIN" --threads 1 run --once --config "$cfg" >"$RUN/$name-i$k.log" 2>&1
      times >"$RUN/$name-i$k.cpu"
    ) &
    pids+=($!)
  done
  for p in "${pids[@]}"; do wait "$p"; done
  t1=$(now)
  local done_n
  done_n=$(cat "$RUN/$name"/ledger/*.jsonl | grep -c '"kind":"processed"' || true)
  if [ "$done_n" != "$FILES" ]; then
    echo "bench/cluster.sh: $name processed $done_n of $FILES recordings (logs in $RUN)" >&2
    trap - EXIT
    exit 1
  fi
  echo "$t0 $t1" | awk '{printf "%.2f", $2 - $1}'
}

# share NAME: how many recordings each instance of run NAME processed, and the CPU seconds
# it used.
share() {
  local f i n cpu out=""
  for f in "$RUN/$1"/ledger/*.jsonl; do
    i=$(basename "$f" .jsonl)
    n=$(grep -c '"kind":"processed"' "$f" || true)
    cpu=$(tail -1 "$RUN/$1-$i.cpu" | awk '{ for (k = 1; k <= 2; k++) { split($k, p, "m"); sub("s", "", p[2]); t += p[1] * 60 + p[2] } } END { printf "%.1f", t }')
    out="$out $i: $n recordings, $cpu s CPU;"
  done
  echo "${out% ;}" | sed 's/;$//'
}

# Warm-up: the remap tables built into the shared cache, on one file.
mkdir -p "$RUN/warm-src" && cp "$BACKLOG/rec$(seq -w 1 "$FILES" | head -1).mp4" "$RUN/warm-src/"
cfg=$(config warm i1 "$RUN/warm-src")
taskset -c 0 "$BIN" --threads 1 run --once --config "$cfg" >"$RUN/warm.log" 2>&1

one=$(instances one 0)
two=$(instances two 0 1)
echo
echo "cluster throughput: $FILES recordings of ${FRAMES} frames 1920x960 H.264, 2 views each (load average: $(cut -d' ' -f1-3 /proc/loadavg))"
printf '%-46s %10s   %s\n' "1 instance on 1 core (s)" "$one" "$(share one)"
printf '%-46s %10s   %s\n' "2 instances on 1 core each (s)" "$two" "$(share two)"
printf '%-46s %10s %8s\n' "speed-up (target >= 1.8)" "$(echo "$one $two" | awk '{printf "%.2f", $1 / $2}')" \
  "$(echo "$one $two" | awk '{ print ($1 / $2 >= 1.8) ? "met" : "not met" }')"
