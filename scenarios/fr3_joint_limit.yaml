# yaml-language-server: $schema=../drake_imp/schemas/scenario.schema.json
# A joint driven into its position limit, and the guard that keeps it inside (docs/driver.md,
# "Joint limits"). The FR3 holds a 5 cm circle with its hand (a 3-D task: the wrist's turn is
# free, in the null space) while its null-space posture, taught with joint 7 at 3.6 rad, pulls
# the wrist past its 3.0508 rad limit. With the robot's reflexes (robot.driver.reflexes) the
# unguarded case is stopped as an FR3 would stop it (joint_velocity_violation: the velocity
# envelope closes near a limit); controller.limits pushes the joint back from 0.15 rad inside
# its limit through the null space, so the robot never has to, and the hand does not notice.
name: fr3_joint_limit
duration: 3.0
robot:
  urdf: models/fr3/fr3.urdf
  end_effector_frame: link8
  gravity: [0.0, 0.0, -9.81]
  initial_positions: [0.0, 0.0, 0.0, -1.5708, 0.0, 1.5708, 0.785]
  driver: {command_delay: 1, torque_filter_hz: 100.0, torque_rate_limit: 1000.0, rate_limiter: franky, reflexes: franka}
  joint_friction: {viscous: [0.21], coulomb: [1.137, 1.137, 1.137, 1.137, 0.763, 0.44, 0.248], stribeck_velocity: 0.002}
  rotor_inertia: [0.195, 0.195, 0.195, 0.195, 0.074, 0.074, 0.074]
controller:
  robot_compensates_gravity: true
  task_axes: [x, y, z]
  nullspace: {natural_frequency: 4.0, damping_ratio: 1.0,
              posture: [0.0, 0.0, 0.0, -1.5708, 0.0, 1.5708, 3.6]}
  driver_model: {mirror: true, limit_command: true}
reference:
  type: lissajous
  anchor: true
  start_from_rest: 0.5
  amplitude: [0.0, 0.05, 0.05]
  angular_frequency: [0.0, 1.5, 1.5]
  phase: [0.0, 0.0, 1.5707963267948966]
  center: [0.5545003, 0.0, 0.5744986]
baseline: guarded
cases:
  unguarded: {}
  guarded:   {controller: {limits: {position_margin: 0.15}}}
