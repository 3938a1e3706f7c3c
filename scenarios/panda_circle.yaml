# yaml-language-server: $schema=../drake_imp/schemas/scenario.schema.json
# Franka Panda of example-robot-data (panda_collision.urdf, unmodified): a 12 cm circle at
# 0.4 Hz in the vertical y-z plane, starting at the hand's ready pose, with the hand's
# orientation held (6-D task on 7 joints: a 1-D null space). Joint disturbance: 10 % of each
# URDF effort limit (87 / 12 N m), sin 2t. Needs `pip install example-robot-data`.
name: panda_circle
duration: 10.0
robot:
  urdf: package://example-robot-data/robots/panda_description/urdf/panda_collision.urdf
  end_effector_frame: panda_hand
  gravity: [0.0, 0.0, -9.81]
  locked_joints: {panda_finger_joint1: 0.0, panda_finger_joint2: 0.0}
  initial_positions: [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]
controller:
  task_axes: [x, y, z, rx, ry, rz]
  # Per-joint posture gains from the model: Kp_i = w^2 A_ii(q0), Kd_i = 2 zeta w A_ii(q0).
  nullspace: {natural_frequency: 20.0, damping_ratio: 1.0, dob_time_constant: 0.005}
  dob: {time_constant: 0.005}
  ismc: {d_max: 10.0, boundary_layer: 0.05}
# Hand at q0: (0.30702, 0, 0.59027) m. Circle of radius 6 cm through it: y = 0.06 sin(w t),
# z = 0.53027 + 0.06 cos(w t), w = 2 pi 0.4 rad/s. Orientation: held at the initial one.
reference:
  type: lissajous
  amplitude: [0.0, 0.06, 0.06]
  angular_frequency: [0.0, 2.5132741228718345, 2.5132741228718345]
  phase: [0.0, 0.0, 1.5707963267948966]
  center: [0.30701957, 0.0, 0.53026956]
disturbance: {type: sinusoid, amplitude: [8.7, 8.7, 8.7, 8.7, 1.2, 1.2, 1.2], angular_frequency: 2.0}
baseline: nominal
cases:
  nominal:   {disturbance: null, controller: {dob: null, ismc: null, nullspace: {dob_time_constant: null}}}
  impedance: {controller: {dob: null, ismc: null, nullspace: {dob_time_constant: null}}}
  dob:       {controller: {ismc: null}}
  proposed:  {}
  impedance_heavy: {controller: {model: {mass_scale: 1.2}, dob: null, ismc: null, nullspace: {dob_time_constant: null}}}
  dob_heavy:       {controller: {model: {mass_scale: 1.2}, ismc: null}}
  proposed_heavy:  {controller: {model: {mass_scale: 1.2}}}
