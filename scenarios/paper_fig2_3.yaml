# yaml-language-server: $schema=../drake_imp/schemas/scenario.schema.json
# The paper's Figs. 2-3: Lissajous tracking under 500 sin(t) N m at all eight joints, cases (a)-(e).
name: paper_fig2_3
duration: 40.0                       # s
robot:
  urdf: models/planar_8link.urdf     # Table 1: 8 links, 1 m, 1 kg, com at 0.5 m
  end_effector_frame: ee
  gravity: [0.0, -9.81, 0.0]
  # Regular octagon hanging below the base: end effector at x_d(0) = (0, 0).
  initial_positions: [-2.748893571891069, 0.7853981633974483, 0.7853981633974483, 0.7853981633974483,
                      0.7853981633974483, 0.7853981633974483, 0.7853981633974483, 0.7853981633974483]
plant_config: {time_step: 0.001, use_sampled_output_ports: false}
simulator_config: {integration_scheme: runge_kutta3, max_step_size: 0.001}
controller:
  period: 0.001                      # 1 kHz, zero-order hold
  task_axes: [x, y]
  model: {mass_scale: 1.0}
  impedance: {stiffness: 400.0, damping: 40.0}   # K, B: omega_n = 20 rad/s, critically damped
  # Posture PD through N^T, plus a joint-space DOB through N^T (docs/paper.md: needed at 500 N m).
  nullspace: {stiffness: 100.0, damping: 20.0, dob_time_constant: 0.005}
  dob: {time_constant: 0.005, order: 2}          # task-space DOB, Q = 1/(tau s + 1)^2
  ismc: {d_max: 92.0, boundary_layer: 0.0}       # m/s^2; phi = 0: unit-vector control
reference: {type: lissajous, amplitude: [2.5, 2.5], angular_frequency: [0.2, 0.37]}
disturbance: {type: sinusoid, amplitude: 500.0, angular_frequency: 1.0}   # N m, every joint
baseline: nominal
cases:
  # (a) PD impedance, no disturbance: the response every robust case should keep.
  nominal:   {disturbance: null, controller: {dob: null, ismc: null, nullspace: {dob_time_constant: null}}}
  # (b) plain PD impedance under the disturbance (no observer anywhere).
  impedance: {controller: {dob: null, ismc: null, nullspace: {dob_time_constant: null}}}
  # (c) ISMC alone: its gain must cover the whole task-space disturbance.
  ismc:      {controller: {dob: null, ismc: {d_max: 3000.0}}}
  # (d) task-space DOB alone.
  dob:       {controller: {ismc: null}}
  # (e) proposed: DOB + ISMC, the paper's unit-vector control (chatters, as in Fig. 5).
  proposed:  {}
  # (e') proposed with a boundary layer phi = 0.1 m/s (> d_max T: no discrete-time chattering).
  proposed_bl: {controller: {ismc: {boundary_layer: 0.1}}}
