# yaml-language-server: $schema=../drake_imp/schemas/scenario.schema.json
# The Panda presses its fingertip point (panda_hand_tcp, a 2 cm tool sphere) 1 cm into a table
# with friction (mu 0.3) while sliding +-5 cm along it at 1 rad/s, hand orientation held
# (6-D task). Joint disturbance: 10 % of each effort limit, sin 2t. The force-aware proposed
# controller keeps the plain impedance's contact force and path; the naive one presses on.
name: panda_table
duration: 6.0
robot:
  urdf: package://example-robot-data/robots/panda_description/urdf/panda_collision.urdf
  end_effector_frame: panda_hand_tcp
  gravity: [0.0, 0.0, -9.81]
  locked_joints: {panda_finger_joint1: 0.0, panda_finger_joint2: 0.0}
  initial_positions: [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]
  tool: {radius: 0.02, stiffness: 1.0e9, dissipation: 2.0, friction: 0.3}
plant_config: {time_step: 0.001, contact_model: point}
controller:
  task_axes: [x, y, z, rx, ry, rz]
  nullspace: {natural_frequency: 20.0, damping_ratio: 1.0, dob_time_constant: 0.005}
  dob: {time_constant: 0.005}
  ismc: {d_max: 10.0, boundary_layer: 0.05}
  external_force: {dob: true, ismc: true}
environment:
  - name: table
    shape: box
    size: [0.6, 0.8, 0.05]
    pose: {position: [0.45, 0.0, 0.425]}        # top at z = 0.45 m
    contact: {stiffness: 1.0e5, dissipation: 2.0, friction: 0.3}
# tcp at q0: (0.30702, 0, 0.48687); the sphere's bottom is 1.7 cm above the table. The
# reference holds z 1 cm below first contact and slides x by +-5 cm.
reference:
  type: lissajous
  amplitude: [0.05, 0.0, 0.0]
  angular_frequency: [1.0, 0.0, 0.0]
  center: [0.30701957, 0.0, 0.46]
disturbance: {type: sinusoid, amplitude: [8.7, 8.7, 8.7, 8.7, 1.2, 1.2, 1.2], angular_frequency: 2.0}
baseline: impedance
cases:
  impedance:           {disturbance: null, controller: {dob: null, ismc: null, nullspace: {dob_time_constant: null}}}
  impedance_dist:      {controller: {dob: null, ismc: null, nullspace: {dob_time_constant: null}}}
  proposed_naive_dist: {controller: {external_force: {dob: false, ismc: false}}}
  proposed_aware_dist: {}
