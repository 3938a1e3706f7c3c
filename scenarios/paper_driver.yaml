# yaml-language-server: $schema=../drake_imp/schemas/scenario.schema.json
# The paper's experiment (Figs. 2-3: 500 sin t N m at all eight joints) behind a robot driver:
# one period of command delay and libfranka's 100 Hz torque low-pass, no rate limit (the
# arm's 500 N m disturbance needs far more than a Panda's 1000 N m/s). Every case shares the
# driver, so the nominal baseline is the same-driver nominal. proposed_bl is the product's
# perfect-robot setting (phi = 0.1 m/s), which goes into a limit cycle here; proposed_aware
# knows the driver (controller.driver_model mirrors robot.driver), widens the boundary layer
# to 0.3 m/s (which ends the cycle) and takes a 3 ms DOB: drake-imp tune's choice (0.83 mm from
# the same-driver nominal over 40 s, chatter 0.32 N m/step as on a perfect robot). See
# docs/driver.md; studies/driver_margin.yaml sweeps the delay and the cutoff. (Plain PD
# impedance is left out: under 500 N m behind this driver it diverges, at 7.3 s.)
name: paper_driver
duration: 40.0
robot:
  urdf: models/planar_8link.urdf
  end_effector_frame: ee
  gravity: [0.0, -9.81, 0.0]
  initial_positions: [-2.748893571891069, 0.7853981633974483, 0.7853981633974483,
                      0.7853981633974483, 0.7853981633974483, 0.7853981633974483,
                      0.7853981633974483, 0.7853981633974483]
  driver: {command_delay: 1, torque_filter_hz: 100.0}
plant_config: {time_step: 0.001, use_sampled_output_ports: false}
simulator_config: {integration_scheme: runge_kutta3, max_step_size: 0.001}
controller:
  period: 0.001
  task_axes: [x, y]
  model: {mass_scale: 1.0}
  impedance: {stiffness: 400.0, damping: 40.0}
  nullspace: {stiffness: 100.0, damping: 20.0, dob_time_constant: 0.005}
  dob: {time_constant: 0.005, order: 2}
  ismc: {d_max: 92.0, boundary_layer: 0.1}
reference: {type: lissajous, amplitude: [2.5, 2.5], angular_frequency: [0.2, 0.37]}
disturbance: {type: sinusoid, amplitude: 500.0, angular_frequency: 1.0}
baseline: nominal
cases:
  nominal:        {disturbance: null, controller: {dob: null, ismc: null, nullspace: {dob_time_constant: null}}}
  dob:            {controller: {ismc: null}}
  proposed_bl:    {}
  proposed_aware: {controller: {driver_model: {mirror: true}, ismc: {boundary_layer: 0.3},
                                dob: {time_constant: 0.003}}}
