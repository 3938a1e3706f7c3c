# yaml-language-server: $schema=../drake_imp/schemas/scenario.schema.json
# Variable impedance on the Panda carrying (docs/variable_impedance.md): soft to approach
# (K = 100 1/s^2), stiff to carry (K = 900) from 2 s, soft again from 5 s, blended over 0.1 s
# (a first-order smoothing, as franka_ros' filter or franky's gains_time_constant), critically
# damped at every tick (B = 2 sqrt(K)). The hand follows panda_circle's 12 cm circle under
# the same 10 % effort disturbances; the controller's model is 15 % heavy. The ISMC follows
# the time-varying nominal (its integral uses the gains of each tick), so the proposed case
# keeps the schedule's nominal response, without a kick at the changes.
# Needs `pip install example-robot-data`.
name: variable_stiffness
duration: 7.0
robot:
  urdf: package://example-robot-data/robots/panda_description/urdf/panda_collision.urdf
  end_effector_frame: panda_hand
  gravity: [0.0, 0.0, -9.81]
  locked_joints: {panda_finger_joint1: 0.0, panda_finger_joint2: 0.0}
  initial_positions: [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]
controller:
  task_axes: [x, y, z, rx, ry, rz]
  model: {mass_scale: 1.15}
  impedance:
    stiffness: 100.0
    damping: 20.0
    schedule: {times: [0.0, 2.0, 5.0], stiffness: [[100.0], [900.0], [100.0]],
               time_constant: 0.1, damping_ratio: 1.0}
  nullspace: {natural_frequency: 20.0, damping_ratio: 1.0, dob_time_constant: 0.005}
  dob: {time_constant: 0.005}
  ismc: {d_max: 10.0, boundary_layer: 0.05}
reference:
  type: lissajous
  amplitude: [0.0, 0.06, 0.06]
  angular_frequency: [0.0, 2.5132741228718345, 2.5132741228718345]
  phase: [0.0, 0.0, 1.5707963267948966]
  center: [0.30701957, 0.0, 0.53026956]
disturbance: {type: sinusoid, amplitude: [8.7, 8.7, 8.7, 8.7, 1.2, 1.2, 1.2], angular_frequency: 2.0}
baseline: nominal
cases:
  # The schedule's own response: no disturbance, an exact model, no robust parts.
  nominal:   {disturbance: null, controller: {model: {mass_scale: 1.0}, dob: null, ismc: null,
                                              nullspace: {dob_time_constant: null}}}
  impedance: {controller: {dob: null, ismc: null, nullspace: {dob_time_constant: null}}}
  dob:       {controller: {ismc: null}}
  proposed:  {}
