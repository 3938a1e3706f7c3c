# yaml-language-server: $schema=../drake_imp/schemas/scenario.schema.json
# The Panda's hand on a fast 3-D circle (6 cm at 5 rad/s) behind a Franka's command path
# (libfranka's 100 Hz low-pass and 1000 N m/s rate limit, one cycle of delay, encoders at
# 1.2e-5 rad, the velocity differentiated through 100 Hz), a 15 % heavy model and joint
# disturbances of 8 % of the effort limits: a case where the rate limit binds, on the
# nominal's start and on the robust cases along the circle. Every controller knows the
# driver and limits its own command (driver_model mirror + limit_command), the nominal too,
# so that the baseline is the nominal under the same limit (docs/tune.md). Needs
# `pip install example-robot-data`.
name: panda_circle_rate_limit
duration: 3.0
robot:
  urdf: package://example-robot-data/robots/panda_description/urdf/panda_collision.urdf
  end_effector_frame: panda_hand
  gravity: [0.0, 0.0, -9.81]
  locked_joints: {panda_finger_joint1: 0.0, panda_finger_joint2: 0.0}
  initial_positions: [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]
  driver: {command_delay: 1, torque_filter_hz: 100.0, torque_rate_limit: 1000.0,
           encoder_resolution: 1.2e-5, velocity: {differentiate: 100.0}}
controller:
  robot_compensates_gravity: true
  task_axes: [x, y, z]
  model: {mass_scale: 1.15}
  nullspace: {natural_frequency: 20.0, damping_ratio: 1.0, dob_time_constant: 0.005}
  dob: {time_constant: 0.005}
  ismc: {d_max: 6.0, boundary_layer: 0.1}
  driver_model: {mirror: true, limit_command: true}
reference:
  type: lissajous
  amplitude: [0.0, 0.06, 0.06]
  angular_frequency: [0.0, 5.0, 5.0]
  phase: [0.0, 0.0, 1.5707963267948966]
  center: [0.30701957, 0.0, 0.53026956]
disturbance: {type: sinusoid, amplitude: [6.96, 6.96, 6.96, 6.96, 0.96, 0.96, 0.96],
              angular_frequency: 2.0}
baseline: nominal
cases:
  nominal:   {disturbance: null, controller: {model: {mass_scale: 1.0}, dob: null, ismc: null,
                                              nullspace: {dob_time_constant: null}}}
  impedance: {controller: {dob: null, ismc: null, nullspace: {dob_time_constant: null}}}
  dob:       {controller: {ismc: null}}
  proposed:  {}
