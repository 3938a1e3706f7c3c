# yaml-language-server: $schema=../drake_imp/schemas/scenario.schema.json
# The Panda's elbow meets a box while the hand moves, under joint disturbances: a collision
# that no sensor of the robot's measures (robot.collision: links, the URDF's link meshes in
# point contact). The hand moves 0.25 m along +y (minimum jerk, 0.3-1.3 s); joint 1 turns,
# so the elbow (links 3 and 4, behind the base) swings toward -y into a box. What the box
# feels (metrics: max/mean_force_box_N): impedance yields; the joint DOB reads the push as a
# disturbance and presses on; the collision monitor detects the push and yields to it while
# the task DOB and ISMC keep the hand on its path (docs/collision.md). Thresholds: drake-imp
# inspect --collision-thresholds over disturbed_free (the disturbance without the box).
name: panda_elbow_box
duration: 2.5
robot:
  urdf: package://example-robot-data/robots/panda_description/urdf/panda_collision.urdf
  end_effector_frame: panda_hand_tcp
  gravity: [0.0, 0.0, -9.81]
  locked_joints: {panda_finger_joint1: 0.0, panda_finger_joint2: 0.0}
  initial_positions: [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]
  collision: links
  link_contact: {model: point, stiffness: 1.0e6, dissipation: 2.0, friction: 0.0}
plant_config: {time_step: 0.001, contact_model: point}
controller:
  task_axes: [x, y, z]
  nullspace: {natural_frequency: 20.0, damping_ratio: 1.0, dob_time_constant: 0.005}
  dob: {time_constant: 0.005}
  ismc: {d_max: 10.0, boundary_layer: 0.05}
environment:
  - name: box
    shape: box
    size: [0.12, 0.08, 0.2]
    pose: {position: [-0.19, -0.195, 0.62]}
    contact: {model: point, stiffness: 1.0e5, dissipation: 2.0, friction: 0.0}
reference: {type: minimum_jerk, start: [0.30701957, 0.0, 0.48707], goal: [0.30701957, 0.25, 0.48707], start_time: 0.3, end_time: 1.3}
disturbance: {type: sinusoid, amplitude: [8.7, 8.7, 8.7, 8.7, 1.2, 1.2, 1.2], angular_frequency: 2.0}
baseline: free
cases:
  free:          {environment: [], disturbance: null, controller: {dob: null, ismc: null, nullspace: {dob_time_constant: null}}}
  impedance:     {controller: {dob: null, ismc: null, nullspace: {dob_time_constant: null}}}
  proposed_joint_dob: {}
  monitor_yield: {controller: {collision: {thresholds: 1.0}}}      # the tool's proposal (0.36 N m peak)
  disturbed_free: {environment: []}
