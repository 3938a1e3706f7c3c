# yaml-language-server: $schema=../drake_imp/schemas/scenario.schema.json
# SO-101 arm of example-robot-data (so101.urdf, unmodified; needs `pip install
# example-robot-data`). Its actuators are declared gripper first, the reverse of the tree's
# joint order: the controller's `actuation` output puts each torque on its own joint.
# A 2 cm step of the hand along x from rest, with a joint disturbance of 5 % of each effort
# limit (0.5 N m, sin 3t) that the controller never sees.
name: so101_step
duration: 1.0
robot:
  urdf: package://example-robot-data/robots/so_arm_description/urdf/so101.urdf
  end_effector_frame: gripper_frame_link
  gravity: [0.0, 0.0, -9.81]
  # A mapping {joint: value} (joints not named start at 0); a list would be read in Drake's
  # velocity order: shoulder_pan, shoulder_lift, elbow_flex, wrist_flex, wrist_roll, gripper.
  initial_positions: {shoulder_lift: -0.8, elbow_flex: 0.8, wrist_flex: 0.5}
controller:
  task_axes: [x, y, z]
  nullspace: {natural_frequency: 5.0, dob_time_constant: 0.005}
  dob: {time_constant: 0.002}
  ismc: {d_max: 50.0, boundary_layer: 0.1}
# Hand at q0: (0.278837, -0.0000097, 0.137043) m; the goal is 2 cm further along x.
reference: {type: setpoint, position: [0.29883667, -0.00000969, 0.13704307]}
disturbance: {type: sinusoid, amplitude: 0.5, angular_frequency: 3.0}
baseline: nominal
cases:
  nominal:   {disturbance: null, controller: {dob: null, ismc: null}}
  impedance: {controller: {dob: null, ismc: null}}
  proposed:  {}
