# yaml-language-server: $schema=../drake_imp/schemas/scenario.schema.json
# The arm's own links hit a post while the hand tracks (robot.collision: links). The paper's
# 8-link arm, with a collision cylinder per link, moves its hand 0.6 m along x (minimum jerk,
# 0.2-1.2 s); link 6 swings outward into a post that no sensor of the robot's sees (contact
# on links before the F/T sensor is a disturbance to the controller, as on a real arm).
# What the post feels, per case (metrics: max_force_post_N): plain impedance yields; the
# DOB reads the post's push as a disturbance and cancels it, so it pushes harder. This is
# where robust control and safety disagree.
# The monitor_* cases add the collision monitor (docs/collision.md): it tells the post's
# sudden push from the disturbances the DOBs reject and yields to it (the joint DOB fades out,
# the posture goes compliant) while the task DOB and ISMC keep the hand on its path. Its
# thresholds, 30 N m, are 3x the fast residual that the paper's 500 sin t leaves (10.3 N m)
# and 3.5x what 200 sin t with a 10 % heavier model leaves here (8.5 N m; drake-imp inspect
# --collision-thresholds over disturbed_free).
name: elbow_bump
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
  # Link 6 at rest runs from (0.924, -2.230) to (1.307, -1.307); the post stands 0.10 m out
  # from its middle (plus the two radii, 0.04 + 0.05 m), across the link's path.
  - name: post
    shape: cylinder
    radius: 0.05
    length: 0.5
    pose: {position: [1.291, -1.842, 0.0]}
    contact: {model: point, stiffness: 1.0e5, dissipation: 2.0, friction: 0.0}
reference: {type: minimum_jerk, start: [0.0, 0.0], goal: [0.6, 0.0], start_time: 0.2, end_time: 1.2}
baseline: free
cases:
  free:      {environment: [], controller: {dob: null, ismc: null}}
  impedance: {controller: {dob: null, ismc: null}}
  dob:       {controller: {ismc: null}}
  proposed:  {}
  proposed_joint_dob: {controller: {nullspace: {dob_time_constant: 0.005}}}
  monitor_yield:     {controller: {nullspace: {dob_time_constant: 0.005}, collision: {thresholds: 30.0}}}
  monitor_compliant: {controller: {nullspace: {dob_time_constant: 0.005}, collision: {thresholds: 30.0, reaction: compliant}}}
  monitor_stop:      {controller: {nullspace: {dob_time_constant: 0.005}, collision: {thresholds: 30.0, reaction: stop}}}
  # 200 sin t N m at every joint and a 10 % heavier controller model, the same monitor.
  disturbed_joint_dob:
    disturbance: {type: sinusoid, amplitude: 200.0, angular_frequency: 1.0}
    controller: {model: {mass_scale: 1.1}, nullspace: {dob_time_constant: 0.005}}
  disturbed_monitor: &disturbed
    disturbance: {type: sinusoid, amplitude: 200.0, angular_frequency: 1.0}
    controller: {model: {mass_scale: 1.1}, nullspace: {dob_time_constant: 0.005}, collision: {thresholds: 30.0}}
  # The same without the post: what the thresholds must stay above (no detection).
  disturbed_free: {<<: *disturbed, environment: []}
