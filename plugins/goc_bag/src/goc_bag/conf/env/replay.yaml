# @package _global_
# env=replay: a recorded ROS 2 bag (a rosbag2 directory or .mcap file) played back, one
# observation per camera frame (perception=replay selects it). Task and seed come from the
# bag's scene metadata; a real robot's bag names them on the command line (docs/perception.md).
env:
  name: replay
  path: ${replay.path}
  realtime: ${replay.realtime}
  profile: ${replay.profile}
  topics: ${replay.topics}
  arm: ${replay.arm}
  arms: ${replay.arms}
  slop: ${replay.slop}
  tolerance: ${replay.tolerance}
  goal_tol: ${replay.goal_tol}
  task: ${replay.task}
  objects: ${replay.objects}
  margins: ${replay.margins}
  tool_rotations: ${replay.tool_rotations}

task: ${goc_bag.recorded:task,${replay.path},${oc.select:replay.topics.scene,null},${replay.task},block_stacking}
seed: ${goc_bag.recorded:seed,${replay.path},${oc.select:replay.topics.scene,null},${replay.seed},0}
max_time: 86400.0     # [s] the recording ends the episode: by default a replay lasts the bag's length

replay:
  path: null          # the rosbag2 directory (or .mcap file) to replay
  realtime: false     # true: pace cycles at the recorded rate (late cycles reported)
  profile: goc        # topic layout: goc (the project's recordings) or realsense (the RealSense
                      #   ROS 2 driver's /camera/<camera>/color/image_raw, ...); topics below override it
  task: null          # null: the task named in the bag's scene metadata (needed without one)
  seed: null          # null: the recorded seed (reported only; a replay draws nothing)
  arm: null           # how every agent's arm is read (a template; '{agent}' stands for its name), e.g.
                      #   {urdf: panda, prefix: '{agent}_'}: /joint_states through the URDF;
                      #   {source: tf, tool_frame: '{agent}_tool0'}: the tool frame on tf.
                      #   null: the project's own {agent}/x.. joints or {agent}/tool frames
  arms: null          # per agent, over arm: {left: {prefix: l_}, right: {...}} (docs/perception.md)
  slop: 0.015         # [s] largest header-stamp difference of a colour and a depth frame that pair
  tolerance: 0.05     # [s] how far past its samples a tf transform or joint state is read
  objects: null      # name -> {id, half}: segmentation ids and half extents [m] where the bag has none
  margins: null      # the recorded world's planner margins [m] where the bag has none (a real robot's
                     #   bag: e.g. ManiSkill's {min_distance: 0.1, clearance: 0.25, approach_height: 0.06});
                     #   {} means: the planner's own margins are the right ones
  tool_rotations: null  # whether tf's tool frames carry the tools' orientations (null: the bag's metadata
                        #   says, else false; arms read through replay.arm/arms always do)
  goal_tol: null      # [m] a goal constraint holds on the final keypoints when max phi <= this; null: the recorded world's goal_slack
  topics:             # topic names over the profile's (null: the profile's); camera topics are templates in {camera}
    color: null              # goc: /{camera}/color/image_raw (raw Image, or CompressedImage on .../compressed)
    depth: null              # goc: /{camera}/aligned_depth_to_color/image_raw (or .../compressedDepth)
    segmentation: null       # goc: /{camera}/segmentation/image_raw
    camera_info: null        # goc: /{camera}/color/camera_info
    joint_states: null       # /joint_states
    tf: null                 # /tf
    tf_static: null          # /tf_static
    keypoints: null          # /goc/keypoints
    scene: null              # /goc/scene
    world_time: null         # /goc/world_time
    decisions: null          # /goc/decisions
    world_frame: null        # world
    tool_frame: null         # "{agent}/tool"
