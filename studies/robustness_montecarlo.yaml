# yaml-language-server: $schema=../drake_imp/schemas/study.schema.json
# How the result spreads over model errors and disturbances: random model mass scale and
# phantom payload (the controller's model is wrong), disturbance amplitude and frequency;
# the distribution of the max deviation from the nominal, impedance against proposed.
name: robustness_montecarlo
scenario: ../scenarios/paper_fig2_3.yaml
cases: [impedance, proposed_bl]
duration: 3.0
random:
  samples: 40
  seed: 1
  parameters:
    controller.model.mass_scale: {uniform: [0.8, 1.2]}
    controller.model.payload_mass: {uniform: [0.0, 1.0]}
    disturbance.amplitude: {normal: [300.0, 50.0]}
    disturbance.angular_frequency: {uniform: [0.5, 2.0]}
