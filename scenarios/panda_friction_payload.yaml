# yaml-language-server: $schema=../drake_imp/schemas/scenario.schema.json
# Unmodelled friction and payload on the Panda's circle: viscous (2 N m s/rad) and Coulomb
# (1 N m, smooth at 0.01 rad/s) friction at every joint, and a 1 kg payload 10 cm below the
# hand, all in the simulated plant only. The nominal is the same controller on the ideal arm.
name: panda_friction_payload
duration: 10.0
robot:
  urdf: package://example-robot-data/robots/panda_description/urdf/panda_collision.urdf
  end_effector_frame: panda_hand
  gravity: [0.0, 0.0, -9.81]
  locked_joints: {panda_finger_joint1: 0.0, panda_finger_joint2: 0.0}
  initial_positions: [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]
  payload: {body: panda_hand, mass: 1.0, com: [0.0, 0.0, 0.1]}        # plant only
  joint_friction: {viscous: 2.0, coulomb: 1.0, stribeck_velocity: 0.01}   # plant only
controller:
  task_axes: [x, y, z, rx, ry, rz]
  # Per-joint posture gains from the model: Kp_i = w^2 A_ii(q0), Kd_i = 2 zeta w A_ii(q0).
  nullspace: {natural_frequency: 20.0, damping_ratio: 1.0, dob_time_constant: 0.005}
  dob: {time_constant: 0.005}
  ismc: {d_max: 60.0, boundary_layer: 0.2}      # the DOB cannot follow Coulomb reversals: a larger gain
# Hand at q0: (0.30702, 0, 0.59027) m. Circle of radius 6 cm through it: y = 0.06 sin(w t),
# z = 0.53027 + 0.06 cos(w t), w = 2 pi 0.4 rad/s. Orientation: held at the initial one.
reference:
  type: lissajous
  amplitude: [0.0, 0.06, 0.06]
  angular_frequency: [0.0, 2.5132741228718345, 2.5132741228718345]
  phase: [0.0, 0.0, 1.5707963267948966]
  center: [0.30701957, 0.0, 0.53026956]
baseline: nominal
cases:
  nominal:   {robot: {payload: null, joint_friction: null}, controller: {dob: null, ismc: null, nullspace: {dob_time_constant: null}}}
  impedance: {controller: {dob: null, ismc: null, nullspace: {dob_time_constant: null}}}
  dob:       {controller: {ismc: null}}
  proposed:  {}
