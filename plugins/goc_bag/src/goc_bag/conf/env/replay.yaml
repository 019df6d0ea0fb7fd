# @package _global_
# env=replay: a recorded ROS 2 bag (MCAP) played back, one observation per control period
# (perception=replay selects it). Task and seed come from the bag's scene metadata.
env:
  name: replay
  path: ${replay.path}
  realtime: ${replay.realtime}
  topics: ${replay.topics}
  goal_tol: ${replay.goal_tol}
  task: ${replay.task}
  objects: ${replay.objects}
  margins: ${replay.margins}
  tool_rotations: ${replay.tool_rotations}

task: ${goc_bag.recorded:task,${replay.path},${replay.topics.scene},${replay.task},block_stacking}
seed: ${goc_bag.recorded:seed,${replay.path},${replay.topics.scene},${replay.seed},0}

replay:
  path: null          # the .mcap file (or rosbag2 directory) to replay
  realtime: false     # true: pace cycles at the recorded rate (late cycles reported)
  task: null          # null: the task named in the bag's scene metadata (needed without one)
  seed: null          # null: the recorded seed (reported only; a replay draws nothing)
  objects: null      # name -> {id, half}: segmentation ids and half extents [m] where the bag has none
  margins: null      # the recorded world's planner margins [m] where the bag has none (a real robot's
                     #   bag: e.g. ManiSkill's {min_distance: 0.1, clearance: 0.25, approach_height: 0.06})
  tool_rotations: null  # whether tf's tool frames carry the tools' orientations (null: the bag's metadata
                        #   says, else false; true for a real robot's tf and a ManiSkill recording)
  goal_tol: null      # [m] a goal constraint holds on the final keypoints when max phi <= this; null: the recorded world's goal_slack
  topics:             # topic names; camera topics are templates in {camera}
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
