# yaml-language-server: $schema=../drake_imp/schemas/scenario.schema.json
# Franka Panda (example-robot-data, unmodified): hold the hand position and rotate the hand
# +-20 deg about its own z axis (world -z at the ready pose, where the hand points down) at
# 1 rad/s. 6-D task; joint disturbance 10 % of each effort limit, sin 2t.
name: panda_orient
duration: 8.0
robot:
  urdf: package://example-robot-data/robots/panda_description/urdf/panda_collision.urdf
  end_effector_frame: panda_hand
  gravity: [0.0, 0.0, -9.81]
  locked_joints: {panda_finger_joint1: 0.0, panda_finger_joint2: 0.0}
  initial_positions: [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]
controller:
  task_axes: [x, y, z, rx, ry, rz]
  nullspace: {natural_frequency: 20.0, damping_ratio: 1.0, dob_time_constant: 0.005}
  dob: {time_constant: 0.005}
  ismc: {d_max: 10.0, boundary_layer: 0.05}
reference:
  type: setpoint
  position: [0.30701957, 0.0, 0.59026956]          # the hand at q0
  # R_d(t) = Rot(axis, amplitude sin(w t)) R(rpy); rpy defaults to the hand at q0.
  orientation: {axis: [0.0, 0.0, -1.0], amplitude: 0.3490658503988659, angular_frequency: 1.0}
disturbance: {type: sinusoid, amplitude: [8.7, 8.7, 8.7, 8.7, 1.2, 1.2, 1.2], angular_frequency: 2.0}
baseline: nominal
cases:
  nominal:   {disturbance: null, controller: {dob: null, ismc: null, nullspace: {dob_time_constant: null}}}
  impedance: {controller: {dob: null, ismc: null, nullspace: {dob_time_constant: null}}}
  proposed:  {}
