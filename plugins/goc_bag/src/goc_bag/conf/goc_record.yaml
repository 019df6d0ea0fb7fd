# goc record [overrides]: `goc run` that also writes the episode as a ROS 2 bag (rosbag2
# directory: metadata.yaml + MCAP file), moved to record.path once it is whole.
defaults:
  - config
  - _self_

record:
  path: null              # null: <run dir>/run, a rosbag2 directory (metadata.yaml, run.mcap);
                          #   a path ending in .mcap: a bare MCAP file; must not exist
  depth_encoding: auto    # auto (16UC1 [mm] when the depths are whole mm, else 32FC1 [m]), 32FC1, 16UC1
  compression: zstd       # zstd-compressed MCAP chunks, or none
  color_format: raw       # raw: sensor_msgs/Image rgb8; jpeg: sensor_msgs/CompressedImage on
                          #   <color topic>/compressed (quality 95), perceived decoded live too
  profile: goc            # goc: every topic; realsense: a real robot's only (no segmentation,
                          #   true keypoints, scene metadata), 16UC1 depth, camera artefacts
  realsense:              # artefacts of profile=realsense (goc_bag/realsense.py)
    depth_noise: 0.001    # sigma of the depth noise at 1 m [m], growing with range squared
    edge_jump: 0.01       # a depth step [m] between neighbours that makes an edge
    edge_holes: 0.5       # probability that an edge pixel has no return
    dropout: 0.002        # probability that any pixel has no return
    rgb_noise: 2.0        # sigma of the colour noise [8-bit levels]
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
