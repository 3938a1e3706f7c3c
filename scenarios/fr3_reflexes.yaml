# yaml-language-server: $schema=../drake_imp/schemas/scenario.schema.json
# Planted violations, each one a reflex an FR3 answers (docs/driver.md, "The robot's
# reflexes"): the plain impedance holds the hand still behind the robot's command path (as in
# fr3_circle), and a case plants a fault (command_fault: a torque added to what the controller
# sends, which reaches a real robot too) or a posture past a joint's limit. `drake-imp run`
# says which reflex stops it and when (the robot's reflexes, robot.driver.reflexes: franka);
# `drake-imp control --driver franka --no-limit-guard` of the same case through libfranka on
# franka-sim (with its reflexes enforced) names the same one (without --no-limit-guard a
# Franka gets the joint-limit guard, controller.limits, which keeps the wrists off their
# limits: no reflex).
name: fr3_reflexes
duration: 2.0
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
  nullspace: {natural_frequency: 4.0, damping_ratio: 1.0}
reference:
  type: setpoint
  anchor: true
  position: [0.5545003, 0.0, 0.6244986]     # the flange at q0: hold the hand
baseline: hold
cases:
  hold: {}
  # A wrist spun toward its limit: 5 N m more on joint 7 from t = 0.5 s.
  spin: {command_fault: {type: step, value: {joint7: 5.0}, start: 0.5}}
  # A torque step of 10 N m on joint 1 at t = 0.5 s, with franky's step limit off (libfranka's
  # low-pass passes 39 % of it in one cycle: 3,900 N m/s).
  torque_step:
    robot: {driver: {torque_rate_limit: null}}
    command_fault: {type: step, value: {joint1: 10.0}, start: 0.5}
  # The posture pulls joint 7 past its 3.0508 rad limit (fr3_joint_limit's unguarded case).
  into_limit: {controller: {nullspace: {posture: [0.0, 0.0, 0.0, -1.5708, 0.0, 1.5708, 3.6]}}}
