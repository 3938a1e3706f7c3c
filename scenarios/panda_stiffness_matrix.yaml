# yaml-language-server: $schema=../drake_imp/schemas/scenario.schema.json
# A full 6 x 6 stiffness matrix on the Panda (docs/variable_impedance.md, "Matrices and
# frames"): stiff (1,600 1/s^2) along a tool axis tilted 30 degrees up from x in the x-z
# plane, soft (100) across it and about every axis; B = 2 sqrt(K) (damping_ratio 1, the
# matrix square root), as CRISP's and the Cartesian-Impedance-Controller's 6 x 6 gains.
# K = 100 I + 1500 a a^T on the position rows, a = (cos 30 deg, 0, sin 30 deg). The hand
# follows panda_circle's 12 cm circle under its 10 % effort disturbances with a 15 % heavy
# model: plain impedance gives way along the soft directions, the proposed controller keeps
# the matrix impedance's own response (the nominal).
# Needs `pip install example-robot-data`.
name: panda_stiffness_matrix
duration: 3.0
robot:
  urdf: package://example-robot-data/robots/panda_description/urdf/panda_collision.urdf
  end_effector_frame: panda_hand
  gravity: [0.0, 0.0, -9.81]
  locked_joints: {panda_finger_joint1: 0.0, panda_finger_joint2: 0.0}
  initial_positions: [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]
controller:
  task_axes: [x, y, z, rx, ry, rz]
  model: {mass_scale: 1.15}
  impedance:
    stiffness: [[1225.0, 0.0, 649.5190528383290, 0.0, 0.0, 0.0],
                [0.0, 100.0, 0.0, 0.0, 0.0, 0.0],
                [649.5190528383290, 0.0, 475.0, 0.0, 0.0, 0.0],
                [0.0, 0.0, 0.0, 100.0, 0.0, 0.0],
                [0.0, 0.0, 0.0, 0.0, 100.0, 0.0],
                [0.0, 0.0, 0.0, 0.0, 0.0, 100.0]]
    damping_ratio: 1.0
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
  # The matrix impedance's own response: no disturbance, an exact model, no robust parts.
  nominal:   {disturbance: null, controller: {model: {mass_scale: 1.0}, dob: null, ismc: null,
                                              nullspace: {dob_time_constant: null}}}
  impedance: {controller: {dob: null, ismc: null, nullspace: {dob_time_constant: null}}}
  dob:       {controller: {ismc: null}}
  proposed:  {}
