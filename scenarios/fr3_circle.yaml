# yaml-language-server: $schema=../drake_imp/schemas/scenario.schema.json
# A Franka Research 3 drawing a 5 cm circle at 1.5 rad/s, starting at the hand, behind the
# robot's own command path: libfranka's 100 Hz low-pass (cutoff_frequency), franky's per-cycle
# torque step limit (max_delta_tau = 1 N m a cycle: 1000 N m/s) and one cycle of command delay;
# the robot adds its own gravity compensation. The model is the URDF an FR3 serves
# (franky.Robot(host).model_urdf; models/fr3/fr3.urdf, Apache-2.0, from franka_description),
# the end effector its flange (link8). The plant side carries the joint friction and damping
# of franky-sim's MuJoCo FR3 (frictionloss, damping), which the served URDF does not, so that
# `drake-imp run` predicts what the emulator shows; plant and model carry its armature.
#
# `drake-imp control --driver franka --host HOST` runs a case against a robot (or an FR3
# emulator) through libfranka: q0 and the circle's centre come from the robot's first state.
name: fr3_circle
duration: 10.0
robot:
  urdf: models/fr3/fr3.urdf
  end_effector_frame: link8
  gravity: [0.0, 0.0, -9.81]
  initial_positions: [0.0, 0.0, 0.0, -1.5708, 0.0, 1.5708, 0.785]
  # reflexes: the robot's own checks (docs/driver.md): a run says when the FR3 would stop.
  driver: {command_delay: 1, torque_filter_hz: 100.0, torque_rate_limit: 1000.0, rate_limiter: franky, reflexes: franka}
  # franky-sim's FR3 (fr3.xml): damping 0.21 N m s/rad, frictionloss per joint [N m] (MuJoCo's
  # is a hard Coulomb constraint: a sharp tanh, v_s = 0.002 rad/s, stands for it).
  joint_friction: {viscous: [0.21], coulomb: [1.137, 1.137, 1.137, 1.137, 0.763, 0.44, 0.248], stribeck_velocity: 0.002}
  # The motors' reflected inertia [kg m^2], which the served URDF leaves out (its wrist is then
  # 600 times lighter than the robot's): franky-sim's armature. Without it in the model the
  # robust cases are 1.6 mm off on the emulator instead of 0.03-0.2 (docs/franka.md). A real
  # FR3's: its URDF's dynamics tags, motor_inertia x gear_ratio^2 (0.61, 0.61, 0.46, 0.46,
  # 0.21, 0.21, 0.21).
  rotor_inertia: [0.195, 0.195, 0.195, 0.195, 0.074, 0.074, 0.074]
controller:
  robot_compensates_gravity: true
  task_axes: [x, y, z, rx, ry, rz]
  nullspace: {natural_frequency: 6.0, damping_ratio: 1.0, dob_time_constant: 0.005}
  dob: {time_constant: 0.005}
  ismc: {d_max: 6.0, boundary_layer: 0.05}
  driver_model: {mirror: true, limit_command: true}
  # The joint-limit guard (docs/driver.md): idle on this circle (every joint more than 1.1 rad
  # from its limits), there for a circle moved elsewhere.
  limits: {}
reference:
  type: lissajous
  anchor: true
  # The circle starts at 75 mm/s: from a hand at rest that step saturated the torque rate and
  # lost the proposed case through libfranka at 0.4 s; a 0.5 s smooth start keeps the command
  # below 200 N m/s.
  start_from_rest: 0.5
  amplitude: [0.0, 0.05, 0.05]
  angular_frequency: [0.0, 1.5, 1.5]
  phase: [0.0, 0.0, 1.5707963267948966]
  center: [0.5545003, 0.0, 0.5744986]     # the flange at q0, 5 cm below: the circle starts at the hand
baseline: nominal
cases:
  nominal:   {robot: {joint_friction: null}, controller: {dob: null, ismc: null, nullspace: {dob_time_constant: null}}}
  impedance: {controller: {dob: null, ismc: null, nullspace: {dob_time_constant: null}}}
  dob:       {controller: {ismc: null}}
  proposed:  {}
