#!/usr/bin/env bash
# Regenerates the pictures in README.md with the program itself.
# The synthetic before/after needs nothing else; the real-footage views need ../shared/data.
set -euo pipefail
BIN=${1:-target/release/flat360}
IMG=docs/img
DATA=${DATA:-../shared/data}
mkdir -p "$IMG"
"$BIN" synth -o "$IMG/synth_ceiling_fisheye.jpg" --projection fisheye --size 640x640 --camera-height 280
"$BIN" flatten "$IMG/synth_ceiling_fisheye.jpg" -o "$IMG/synth_ceiling_fisheye_flat.jpg" --projection fisheye \
  --azimuth 30 --elevation -35 --hfov 90 --size 854x480 --quality 88
if [ -d "$DATA" ]; then
  "$BIN" flatten "$DATA/theta_s_equirect_jobsite.jpg" -o "$IMG/jobsite_flat.jpg" --azimuth 0 --hfov 100 \
    --size 854x480 --quality 85
  "$BIN" flatten "$DATA/ceiling_fisheye_lunch.jpg" -o "$IMG/lunch_flat.jpg" --projection fisheye \
    --azimuth 0 --elevation -30 --hfov 90 --size 854x480 --quality 85
fi
