# yaml-language-server: $schema=../drake_imp/schemas/scenario.schema.json
# A second scene of the collision monitor (docs/collision.md): the paper's 8-link arm moves
# its hand 0.6 m along -x (minimum jerk, 0.2-1.2 s) and link 4 swings up into a post 0.15 m
# from its axis at rest (link 4 runs from (-0.924, -2.230) to (0, -2.613); the post stands
# over its middle). Unlike elbow_bump, the task keeps link 4 pressed on the post after the
# first touch: the contact does not end. The monitor (elbow_bump's 30 N m) yields to it and,
# its release judging the residual against the pre-contact baseline, stays yielded while the
# contact lasts: the post feels what plain impedance gives it, not the joint DOB's squeeze.
name: link4_post
duration: 2.5
robot:
  urdf: models/planar_8link_collision.urdf
  collision: links
  link_contact: {model: point, stiffness: 1.0e6, dissipation: 2.0, friction: 0.0}
plant_config: {time_step: 0.001, contact_model: point}
controller:
  task_axes: [x, y]
  nullspace: {stiffness: 100.0, damping: 20.0}
  dob: {time_constant: 0.005}
  ismc: {d_max: 25.0, boundary_layer: 0.1}
environment:
  - name: post
    shape: cylinder
    radius: 0.05
    length: 0.5
    pose: {position: [-0.4045634, -2.2829322, 0.0]}
    contact: {model: point, stiffness: 1.0e5, dissipation: 2.0, friction: 0.0}
reference: {type: minimum_jerk, start: [0.0, 0.0], goal: [-0.6, 0.0], start_time: 0.2, end_time: 1.2}
baseline: free
cases:
  free:      {environment: [], controller: {dob: null, ismc: null}}
  impedance: {controller: {dob: null, ismc: null}}
  proposed_joint_dob: {controller: {nullspace: {dob_time_constant: 0.005}}}
  monitor_yield:      {controller: {nullspace: {dob_time_constant: 0.005}, collision: {thresholds: 30.0}}}
  # The release of before (0.5 of the thresholds): taken while the contact lasts, then the
  # joint DOB squeezes the post again, too slowly to be detected.
  monitor_yield_early_release:
    controller: {nullspace: {dob_time_constant: 0.005}, collision: {thresholds: 30.0, release: {fraction: 0.5}}}
  # 200 sin 1.3t N m at every joint and a 10 % heavier controller model, the same monitor;
  # and without the post (what the thresholds must stay above: no detection).
  disturbed_joint_dob:
    disturbance: {type: sinusoid, amplitude: 200.0, angular_frequency: 1.3}
    controller: {model: {mass_scale: 1.1}, nullspace: {dob_time_constant: 0.005}}
  disturbed_monitor: &disturbed
    disturbance: {type: sinusoid, amplitude: 200.0, angular_frequency: 1.3}
    controller: {model: {mass_scale: 1.1}, nullspace: {dob_time_constant: 0.005}, collision: {thresholds: 30.0}}
  disturbed_free: {<<: *disturbed, environment: []}
