#!/usr/bin/env bash
# fitam's rosbag2 MCAP import/export against PyPI's `mcap` + `mcap-ros2-support` (no ROS):
# 1. mcap_ros2.writer writes a bag (Image and CompressedImage, CameraInfo, Odometry, /tf_static,
#    OccupancyGrid) and `fitam import` must give the poses, pixels and map cells it knows;
# 2. `fitam collect --mcap` exports a short drive and mcap_ros2.decoder decodes every message.
# Tiny bags: about a minute with the debug build. Usage: bag_interop.sh [PYTHON]
set -euo pipefail
cd "$(dirname "$0")/../.."
PY=${1:-/tmp/fitam-venv/bin/python}
OUT=${FITAM_BAG_INTEROP_DIR:-/tmp/fitam-bag-interop}
rm -rf "$OUT" && mkdir -p "$OUT"
cargo build --quiet --bin fitam
FITAM="${CARGO_TARGET_DIR:-target}/debug/fitam"

"$PY" tests/python/ros2_bag_interop.py write "$OUT/py.mcap" "$OUT/expected.json"
"$FITAM" import --list "$OUT/py.mcap"
for topic in /camera/image_raw /camera/image/compressed; do
  "$FITAM" import "$OUT/py.mcap" --out "$OUT/log-${topic##*/}" --image-topic "$topic" \
    --world-frame map --max-gap 0.15 --strict
  "$PY" tests/python/ros2_bag_interop.py check-import "$OUT/log-${topic##*/}" "$OUT/expected.json"
done

"$FITAM" demo-config | "$PY" -c '
import json, sys
c = json.load(sys.stdin)
c["train_world"]["width"] = c["train_world"]["height"] = 200
print(json.dumps(c))' > "$OUT/tiny-demo.json"
"$FITAM" collect --config "$OUT/tiny-demo.json" --seconds 40 --out "$OUT/collected" --mcap "$OUT/drive.mcap"
"$PY" tests/python/ros2_bag_interop.py check-export "$OUT/drive.mcap" "$OUT/collected"
