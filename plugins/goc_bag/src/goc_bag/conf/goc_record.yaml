# goc record [overrides]: `goc run` that also writes the episode as a ROS 2 bag (MCAP).
defaults:
  - config
  - _self_

record:
  path: null              # null: <run dir>/run.mcap
  depth_encoding: auto    # auto (16UC1 [mm] when the depths are whole mm, else 32FC1 [m]), 32FC1, 16UC1
  compression: zstd       # zstd-compressed MCAP chunks, or none
  topics:                 # topic names; camera topics are templates in {camera}
    color: /{camera}/color/image_raw
    depth: /{camera}/aligned_depth_to_color/image_raw
    segmentation: /{camera}/segmentation/image_raw
    camera_info: /{camera}/color/camera_info
    joint_states: /joint_states
    tf: /tf
    tf_static: /tf_static
    keypoints: /goc/keypoints
    scene: /goc/scene
    world_time: /goc/world_time
    decisions: /goc/decisions
    world_frame: world
    tool_frame: "{agent}/tool"
