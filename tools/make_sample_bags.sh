#!/usr/bin/env bash
# Regenerates the sample ROS 2 bags goc-bag ships, plugins/goc_bag/src/goc_bag/samples/ (replayed in CI by plugins/goc_bag/tests/test_bag_sample.py
# and by `goc run -m +experiment=table5`): one short recorded episode per task in the kinematic
# world with its RGB-D camera, each a few hundred kB.
set -euo pipefail
cd "$(dirname "$0")/.."
GOC=${GOC:-.venv/bin/goc}
OUT=plugins/goc_bag/src/goc_bag/samples
mkdir -p "$OUT"

record() {  # DIR NAME OVERRIDES...
  local dir=$1 name=$2; shift 2
  rm -f "$dir/$name.mcap"
  "$GOC" record "$@" record.path="$dir/$name.mcap" hydra.run.dir="outputs/sample_bags/$name" progress=false
}

record "$OUT" block_stacking env=kinematic env.cameras=true perception=rgbd task=block_stacking seed=0
# recorded with ground truth (as this sample bag always was; rgbd now takes the handle, an
# offset keypoint, too); the camera frames are still recorded
record "$OUT" pick_and_pour env=kinematic env.cameras=true perception=ground_truth task=pick_and_pour seed=0
record "$OUT" cloth_folding env=kinematic env.cameras=true perception=klt task=cloth_folding seed=0
# a real robot's bag (record.profile=realsense: no segmentation, no true keypoints, no scene
# metadata, camera artefacts), in a folder of its own: the bags above replay with their
# recorded decisions, this one with perception=replay replay.task=block_stacking and the
# color segmenter (plugins/goc_bag/tests/test_bag_realsense.py)
# it is test data only: tests/data/realsense
mkdir -p tests/data/realsense
record tests/data/realsense block_stacking env=kinematic env.cameras=true env.camera_size=96 perception=rgbd \
  perception.segmenter=color record.profile=realsense task=block_stacking seed=0
ls -l "$OUT"/*.mcap tests/data/realsense/*.mcap
