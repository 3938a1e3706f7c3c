# yaml-language-server: $schema=../drake_imp/schemas/scenario.schema.json
# Impedance control in contact: the paper's 8-link arm with a 5 cm tool sphere pushes on a
# stiff frictionless wall whose face is at x = 0.10 m (first contact at x = 0.05 m). The hand
# is commanded 5 cm past first contact: from (0, 0) to (0.10, 0), minimum jerk, 0.5-1.5 s,
# then held until 8 s. Without force awareness the DOB and the ISMC read the contact force
# as a disturbance and cancel it: the wall force climbs towards k_wall x 5 cm. With it
# (controller.external_force, the F/T sensor's reading), they keep the plain impedance force.
name: contact_wall
duration: 8.0
robot:
  urdf: models/planar_8link.urdf
  tool: {radius: 0.05, stiffness: 1.0e9, dissipation: 2.0, friction: 0.0}
plant_config: {time_step: 0.001, contact_model: point}
controller:
  task_axes: [x, y]
  dob: {time_constant: 0.005}
  ismc: {d_max: 25.0, boundary_layer: 0.1}
  nullspace: {dob_time_constant: 0.005}
  external_force: {dob: true, ismc: true}
environment:
  - name: wall
    shape: box
    size: [0.2, 4.0, 1.0]
    pose: {position: [0.2, 0.0, 0.0]}          # face at x = 0.10 m
    contact: {stiffness: 1.0e5, dissipation: 2.0, friction: 0.0}
reference: {type: minimum_jerk, start: [0.0, 0.0], goal: [0.10, 0.0], start_time: 0.5, end_time: 1.5}
disturbance: {type: sinusoid, amplitude: 30.0, angular_frequency: 1.0}
baseline: impedance
cases:
  impedance:           {disturbance: null, controller: {dob: null, ismc: null, nullspace: {dob_time_constant: null}}}
  impedance_dist:      {controller: {dob: null, ismc: null, nullspace: {dob_time_constant: null}}}
  dob_naive:           {disturbance: null, controller: {ismc: null, external_force: {dob: false, ismc: false}}}
  dob_aware_dist:      {controller: {ismc: null}}
  proposed_naive_dist: {controller: {external_force: {dob: false, ismc: false}}}
  proposed_aware_dist: {}
