# The paper's Figs. 2-3: Lissajous tracking under 500 sin(t) N m at all eight joints.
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
  nullspace: {stiffness: 400.0, damping: 40.0}
reference: {type: lissajous, amplitude: [2.5, 2.5], angular_frequency: [0.2, 0.37]}
disturbance: {type: sinusoid, amplitude: 500.0, angular_frequency: 1.0}   # N m, every joint
baseline: nominal
cases:
  nominal:   {disturbance: null}
  impedance: {}
