#!/usr/bin/env bash
# Coverage-guided fuzzing of every parser of outside bytes with AFL++ (cargo-afl, stable Rust).
# Each target runs for FUZZ_SECONDS (default 60: `make fuzz` is a short pass; the long runs of
# the closing notes use FUZZ_SECONDS=1200) from its corpus in fuzz/corpus/<target>/; findings go
# to fuzz/out/<target>/ (not committed). Prints executions and crashes per target and exits
# non-zero when any target crashed: turn each crash into a regression test, then add the
# input to the corpus.
set -euo pipefail
cd "$(dirname "$0")/.."
secs=${FUZZ_SECONDS:-60}
# FUZZ_EXECS stops a target after that many executions when it comes before FUZZ_SECONDS
# (the long runs: FUZZ_SECONDS=1200 FUZZ_EXECS=10000000, "10 million or 20 minutes").
execs_cap=()
if [ -n "${FUZZ_EXECS:-}" ]; then execs_cap=(-E "$FUZZ_EXECS"); fi
targets=${FUZZ_TARGETS:-"ledger_line ledger_file proof config lut still sidecar"}
command -v cargo-afl >/dev/null 2>&1 || cargo install cargo-afl --locked
cargo afl config --build >/dev/null 2>&1 || true   # the AFL++ runtime, built once per toolchain
cd fuzz
cargo afl build --release --locked 2>&1 | tail -1
crashed=0
mkdir -p out
for t in $targets; do
  rm -rf "out/$t"
  AFL_NO_UI=1 AFL_SKIP_CPUFREQ=1 AFL_I_DONT_CARE_ABOUT_MISSING_CRASHES=1 AFL_QUIET=1 \
    cargo afl fuzz -V "$secs" "${execs_cap[@]}" -i "corpus/$t" -o "out/$t" "target/release/$t" >"out-$t.log" 2>&1 || true
  stats="out/$t/default/fuzzer_stats"
  execs=$(awk -F' *: *' '/^execs_done/{print $2}' "$stats" 2>/dev/null || echo "?")
  crashes=$(awk -F' *: *' '/^saved_crashes/{print $2}' "$stats" 2>/dev/null || echo "?")
  took=$(awk -F' *: *' '/^run_time/{print $2}' "$stats" 2>/dev/null || echo "$secs")
  echo "fuzz $t: ${execs} executions in ${took} s, ${crashes} crashes"
  if [ "$crashes" != "0" ]; then crashed=1; fi
done
exit $crashed
