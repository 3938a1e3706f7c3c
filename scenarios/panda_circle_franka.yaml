# yaml-language-server: $schema=../drake_imp/schemas/scenario.schema.json
# panda_circle behind a Franka driver as libfranka runs it (1 kHz torque control): each torque
# command through its first-order low-pass at 100 Hz (lowpassFilter, the default cutoff), its
# rate limit of 1000 N m/s per joint (limitRate, kMaxTorqueRate), and one period of command
# delay; the robot adds its own gravity compensation (the command leaves g(q) out, as a
# libfranka torque command does). Every case shares the driver, so the nominal baseline is the
# same-driver nominal; `proposed_perfect` is the proposed controller on a perfect robot.
# `*_aware`: the controller knows the driver (controller.driver_model): its DOBs compare the
# motion with the torque that acts, the rate limit drives the ISMC's anti-windup, and it
# rate-limits its own command (limit_command), so that the robot's limiter never acts.
# Needs `pip install example-robot-data`.
name: panda_circle_franka
duration: 10.0
robot:
  urdf: package://example-robot-data/robots/panda_description/urdf/panda_collision.urdf
  end_effector_frame: panda_hand
  gravity: [0.0, 0.0, -9.81]
  locked_joints: {panda_finger_joint1: 0.0, panda_finger_joint2: 0.0}
  initial_positions: [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]
  driver: {command_delay: 1, torque_filter_hz: 100.0, torque_rate_limit: 1000.0}
controller:
  robot_compensates_gravity: true
  task_axes: [x, y, z, rx, ry, rz]
  nullspace: {natural_frequency: 20.0, damping_ratio: 1.0, dob_time_constant: 0.005}
  dob: {time_constant: 0.005}
  ismc: {d_max: 10.0, boundary_layer: 0.05}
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
  dob_aware: {controller: {ismc: null, driver_model: {mirror: true, limit_command: true}}}
  proposed_aware: {controller: {driver_model: {mirror: true, limit_command: true}}}
  proposed_perfect: {robot: {driver: {command_delay: 0, torque_filter_hz: null, torque_rate_limit: null}}}
