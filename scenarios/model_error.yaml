# yaml-language-server: $schema=../drake_imp/schemas/scenario.schema.json
# Model error instead of a disturbance: the controller's model believes every link is 30% heavier
# and that a 1 kg payload sits at the end effector; the true arm is the paper's Table 1 robot.
# The paper's premise: a numerical model of a high-DOF robot always has errors.
name: model_error
duration: 20.0
robot:
  urdf: models/planar_8link.urdf
  end_effector_frame: ee
  gravity: [0.0, -9.81, 0.0]
plant_config: {time_step: 0.001, use_sampled_output_ports: false}
controller:
  period: 0.001
  task_axes: [x, y]
  model: {mass_scale: 1.3, payload_mass: 1.0}
  impedance: {stiffness: 400.0, damping: 40.0}
  nullspace: {stiffness: 100.0, damping: 20.0, dob_time_constant: 0.005}
  dob: {time_constant: 0.005}
  # Boundary layer phi = 0.1 m/s, > 3 d_max T: with a 30% model gain error and the DOB in the
  # loop, phi = d_max T (deadbeat) limit-cycles (chatter 169 N m/step, measured); 0.1 does not.
  ismc: {d_max: 30.0, boundary_layer: 0.1}
reference: {type: lissajous, amplitude: [2.5, 2.5], angular_frequency: [0.2, 0.37]}
disturbance: null
baseline: exact_model
cases:
  # PD impedance with a perfect model: the reference response.
  exact_model: {controller: {model: {mass_scale: 1.0, payload_mass: 0.0}, dob: null, ismc: null,
                             nullspace: {dob_time_constant: null}}}
  # PD impedance with the wrong model.
  impedance:   {controller: {dob: null, ismc: null, nullspace: {dob_time_constant: null}}}
  # DOB + ISMC with the wrong model.
  proposed:    {}
