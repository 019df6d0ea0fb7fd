# goc robot-sim [overrides]: a world (env=kinematic, env=maniskill, ...) served as a ROS 2
# cell over DDS: it publishes the cameras, /tf, /tf_static, /joint_states (and /clock on
# sim time) and moves its arms by the twists, poses and gripper commands it receives
# (goc_ros2/robot_sim.py). The planner, perception and solver nodes are not used.
defaults:
  - config
  - _self_

robot_sim:
  domain_id: 0            # the DDS domain (ROS_DOMAIN_ID), 0..232
  loopback: false         # true: DDS on 127.0.0.1 only (tests, one machine)
  profile: realsense      # sensor topic names: realsense (the RealSense driver's,
                          #   /camera/{camera}/color/image_raw, ...) or goc (the project's, plus
                          #   segmentation, the true keypoints and the world time)
  topics:                 # topic names (null: the profile's); camera topics are templates
                          #   in {camera}, the planner's in {agent} (goc_ros2/topics.py)
    color: null           # sensor_msgs/Image rgb8 per camera
    depth: null           # sensor_msgs/Image 16UC1 [mm], aligned to the colour
    segmentation: null    # sensor_msgs/Image 32SC1 object ids (profile goc)
    camera_info: null     # sensor_msgs/CameraInfo per camera
    joint_states: null    # sensor_msgs/JointState of every arm
    tf: null              # tf2_msgs/TFMessage: tool frames, arm links, every step
    tf_static: null       # tf2_msgs/TFMessage: camera optical frames, fixed links (latched)
    keypoints: null       # tf2_msgs/TFMessage: the true keypoints (profile goc)
    scene: null           # (unused by robot-sim)
    world_time: null      # std_msgs/Float64: the exact world time [s] (profile goc)
    decisions: null       # (unused by robot-sim)
    world_frame: null     # the root frame (world)
    tool_frame: null      # an agent's tool frame ({agent}/tool)
    twist: null           # geometry_msgs/TwistStamped per arm, subscribed
    pose: null            # geometry_msgs/PoseStamped per arm, subscribed
    gripper: null         # std_msgs/Bool per arm, subscribed (true closes)
    graph: null           # (the planner's; unused by robot-sim)
    plan: null            # (the planner's; unused by robot-sim)
    clock: null           # rosgraph_msgs/Clock on sim time (/clock)
  convention: auto        # how a twist's angular velocity and a pose's orientation give theta:
                          #   goc (about world x), approach (about the tool's y axis), auto
                          #   (approach for a world with tool orientations, e.g. maniskill)
  sim_time: auto          # publish /clock and step in lockstep with the planner's answers;
                          #   auto: false for the kinematic world (real time), true otherwise
  hold_timeout: 0.5       # [s] an arm without a fresh command for this long holds still
                          #   (wall time in real time, world time on sim time)
  command_timeout: 2.0    # [s, wall] sim time: longest wait for the commands answering an
                          #   observation before stepping without them
  max_time: ${max_time}   # [s] of world time; null: until the world ends it or a signal
  record_verdict: null    # where the world's verdict goes as JSON (null: <run dir>/verdict.json)
