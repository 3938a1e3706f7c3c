# yaml-language-server: $schema=../drake_imp/schemas/scenario.schema.json
# Compliance to a measured push: a person pushes the paper arm's hand (a 10 N, 5 N step at
# t = 0.5 s, measured by the F/T sensor) while it holds (0, 0), under 30 sin t N m of joint
# disturbance. The force-aware proposed controller complies like the impedance it is meant to
# have: with the natural inertia the hand gives (Lambda K)^-1 F; with a target inertia M_d it
# follows M_d e'' + M_d B e' + M_d K e = F (offset F / (M_d K)); a naive DOB rejects the push.
name: push_compliance
duration: 2.0
controller:
  task_axes: [x, y]
  dob: {time_constant: 0.005}
  ismc: {d_max: 25.0, boundary_layer: 0.1}
  nullspace: {dob_time_constant: 0.005}
  external_force: {dob: true, ismc: true}
reference: {type: setpoint, position: [0.0, 0.0]}
disturbance:
  - {type: wrench, force: [10.0, 5.0, 0.0], start: 0.5, measured: true}
  - {type: sinusoid, amplitude: 30.0, angular_frequency: 1.0}
baseline: natural
cases:
  natural:        {}
  target_inertia: {controller: {impedance: {inertia: [2.0, 2.0]}}}
  dob_naive:      {controller: {ismc: null, external_force: {dob: false, ismc: false}}}
