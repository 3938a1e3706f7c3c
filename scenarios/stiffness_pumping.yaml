# yaml-language-server: $schema=../drake_imp/schemas/scenario.schema.json
# A stiffness that pumps energy (docs/variable_impedance.md): the paper's arm holds its hand
# 1.1 cm from a setpoint with a lightly damped impedance (K0 = 100 1/s^2, omega_0 = 10 rad/s,
# B = 0.4 1/s: zeta = 0.02) whose stiffness oscillates at twice the natural frequency,
# K = 100 + 30 sin(20 t): a swing pumped at the right moment (parametric resonance, the
# Mathieu equation). No disturbance, an exact model. Without a tank the error grows about
# 15-fold in 5 s; with an energy tank the changes that would add energy are paid from it
# (refilled by half the damping's dissipation) or not made, and the error decays.
name: stiffness_pumping
duration: 5.0
robot:
  urdf: models/planar_8link.urdf
  end_effector_frame: ee
  gravity: [0.0, -9.81, 0.0]
  initial_positions: [-2.748893571891069, 0.7853981633974483, 0.7853981633974483,
                      0.7853981633974483, 0.7853981633974483, 0.7853981633974483,
                      0.7853981633974483, 0.7853981633974483]
plant_config: {time_step: 0.001, use_sampled_output_ports: false}
simulator_config: {integration_scheme: runge_kutta3, max_step_size: 0.001}
controller:
  period: 0.001
  task_axes: [x, y]
  impedance:
    stiffness: 100.0
    damping: 0.4
    schedule: {mean: [100.0], amplitude: [30.0], angular_frequency: 20.0}
  nullspace: {stiffness: 100.0, damping: 20.0}
reference: {type: setpoint, position: [0.01, 0.005]}
disturbance: null
baseline: pumped
cases:
  pumped: {}
  # The tank of Ferraguti et al. (all the dissipation refills it): the storage stays below
  # V(0) + 0.01 J/kg, the error no longer grows (but does not decay either).
  tank_full_refill: {controller: {impedance: {tank: {initial: 0.01, max: 0.05, refill: 1.0}}}}
  tank: {controller: {impedance: {tank: {initial: 0.01, max: 0.05, refill: 0.5}}}}
