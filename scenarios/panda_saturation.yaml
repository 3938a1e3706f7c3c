# yaml-language-server: $schema=../drake_imp/schemas/scenario.schema.json
# Actuator limits and windup: the Panda's circle (scenarios/panda_circle.yaml) with the
# controller clipping at the URDF effort limits (87 N m joints 1-4, 12 N m joints 5-7), and a
# joint-torque pulse of -70 N m (joint 4) and -11 N m (joint 6) for 2.0-2.5 s that demands
# more than the limits. Cases with and without anti-windup of the DOB and the ISMC.
name: panda_saturation
duration: 5.0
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
  torque_limits: urdf                 # the controller clips; tau_raw is logged too
  anti_windup: {dob: true, ismc: reset}
# Hand at q0: (0.30702, 0, 0.59027) m. Circle of radius 6 cm through it: y = 0.06 sin(w t),
# z = 0.53027 + 0.06 cos(w t), w = 2 pi 0.4 rad/s. Orientation: held at the initial one.
reference:
  type: lissajous
  amplitude: [0.0, 0.06, 0.06]
  angular_frequency: [0.0, 2.5132741228718345, 2.5132741228718345]
  phase: [0.0, 0.0, 1.5707963267948966]
  center: [0.30701957, 0.0, 0.53026956]
disturbance: {type: pulse, value: [0.0, 0.0, 0.0, -70.0, 0.0, -11.0, 0.0], start: 2.0, stop: 2.5}
baseline: nominal
cases:
  nominal:         {disturbance: null, controller: {dob: null, ismc: null, nullspace: {dob_time_constant: null}}}
  impedance:       {controller: {dob: null, ismc: null, nullspace: {dob_time_constant: null}}}
  dob:             {controller: {ismc: null}}
  dob_no_aw:       {controller: {ismc: null, anti_windup: {dob: false}}}
  proposed:        {}
  proposed_no_aw:  {controller: {anti_windup: {dob: false, ismc: none}}}
  proposed_freeze: {controller: {anti_windup: {ismc: freeze}}}
