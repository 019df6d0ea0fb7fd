# @package _global_
# perception=replay replay.path=FILE.mcap: replay a recorded bag (env=replay) through the
# perception source replay.perception and GoC-MPC.
defaults:
  - override /env: replay

perception:
  name: replay
  source: ${goc_bag.recorded:perception,${replay.path},${replay.topics.scene},${replay.perception},rgbd}
  params: ${replay.perception_params}

replay:
  perception: null        # the source that turns the recorded frames into keypoints
                          #   (null: the one the bag was recorded with, else rgbd)
  perception_params: null # its parameters (e.g. {min_pixels: 10})
