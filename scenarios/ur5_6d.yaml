# yaml-language-server: $schema=../drake_imp/schemas/scenario.schema.json
# UR5 of example-robot-data (ur5_robot.urdf, unmodified: STL collision meshes, which Drake's
# point contact cannot use, are dropped with a notice). A 6-D task on 6 joints: the null space
# is empty. An 8 cm circle of the tool in the horizontal plane, tool orientation held.
name: ur5_6d
duration: 5.0
robot:
  urdf: package://example-robot-data/robots/ur_description/urdf/ur5_robot.urdf
  end_effector_frame: tool0
  gravity: [0.0, 0.0, -9.81]
  initial_positions: [0.0, -1.2, 1.5, -1.9, -1.5708, 0.0]
controller:
  task_axes: [x, y, z, rx, ry, rz]
  nullspace: {natural_frequency: 20.0, damping_ratio: 1.0}
  dob: {time_constant: 0.005}
  ismc: {d_max: 10.0, boundary_layer: 0.05}
# Tool at q0: (0.62575, 0.10915, 0.28986) m; circle of radius 4 cm through it at 0.5 Hz.
reference:
  type: lissajous
  amplitude: [0.04, 0.04, 0.0]
  angular_frequency: [3.141592653589793, 3.141592653589793, 0.0]
  phase: [1.5707963267948966, 0.0, 0.0]
  center: [0.58574555, 0.1091497, 0.28985664]
disturbance: {type: sinusoid, amplitude: [15.0, 15.0, 15.0, 1.5, 1.5, 1.5], angular_frequency: 2.0}
baseline: nominal
cases:
  nominal:   {disturbance: null, controller: {dob: null, ismc: null}}
  impedance: {controller: {dob: null, ismc: null}}
  proposed:  {}
