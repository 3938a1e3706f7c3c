# yaml-language-server: $schema=../../drake_imp/schemas/scenario.schema.json
# The corpus base (tests/test_corpus.py): the paper's arm with every key that needs no
# contact geometry. Each leaf of it is mutated in turn; every mutation must be refused at
# load with one line, except the ones the test lists as meaningful.
name: every_key_planar
duration: 0.5
robot:
  urdf: ../../models/planar_8link.urdf
  end_effector_frame: ee
  gravity: [0.0, -9.81, 0.0]
  initial_positions: [-2.748893571891069, 0.7853981633974483, 0.7853981633974483, 0.7853981633974483,
                      0.7853981633974483, 0.7853981633974483, 0.7853981633974483, 0.7853981633974483]
  initial_velocities: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
  packages: {drake_imp_models: ../../models}
  base_pose: {position: [0.0, 0.0, 0.0], rpy: [0.0, 0.0, 0.0]}
  payload: {body: link8, mass: 0.5, com: [0.5, 0.0, 0.0]}
  joint_friction: {viscous: [0.1], coulomb: [0.2], stribeck_velocity: 0.01}
  tool: {radius: 0.05, stiffness: 1.0e9, dissipation: 2.0, friction: 0.0}
plant_config: {time_step: 0.001, use_sampled_output_ports: false, penetration_allowance: 0.001,
               stiction_tolerance: 0.0001, contact_model: point,
               discrete_contact_approximation: sap, sap_near_rigid_threshold: 1.0,
               contact_surface_representation: polygon, adjacent_bodies_collision_filters: true}
simulator_config: {integration_scheme: runge_kutta3, max_step_size: 0.001, accuracy: 0.0001,
                   use_error_control: true, start_time: 0.0, target_realtime_rate: 0.0,
                   publish_every_time_step: false}
controller:
  period: 0.001
  task_axes: [x, y, rz]
  model: {mass_scale: [1.1], payload_mass: 0.1, com_offset: {link3: [0.01, 0.0, 0.0]}}
  impedance: {stiffness: [400.0, 400.0, 400.0], damping: [40.0], inertia: null}
  nullspace: {stiffness: [100.0], damping: [20.0], posture: [-2.748893571891069, 0.7853981633974483,
              0.7853981633974483, 0.7853981633974483, 0.7853981633974483, 0.7853981633974483,
              0.7853981633974483, 0.7853981633974483], dob_time_constant: 0.005}
  dob: {time_constant: 0.005, order: 2}
  ismc: {d_max: 50.0, boundary_layer: 0.1}
  joint_damping_compensation: true
  torque_limits: [900.0]
  anti_windup: {dob: true, ismc: reset}
reference:
  type: lissajous
  amplitude: [2.5, 2.5]
  angular_frequency: [0.2, 0.37]
  phase: [0.0, 0.0]
  center: [0.0, 0.0]
  orientation: {rpy: [0.0, 0.0, 2.748893571891069], axis: [0.0, 0.0, 1.0], amplitude: 0.1, angular_frequency: 1.0}
disturbance:
  - {type: sinusoid, amplitude: [50.0], angular_frequency: 1.0, phase: 0.0}
  - {type: step, value: [5.0], start: 0.1}
  - {type: pulse, value: [5.0], start: 0.1, stop: 0.2}
  - {type: noise, std: [1.0], seed: 3}
  - {type: wrench, force: [1.0, 0.0, 0.0], moment: [0.0, 0.0, 0.0], start: 0.1, stop: 0.3,
     measured: false}
baseline: nominal
cases:
  nominal: {disturbance: null, controller: {dob: null, ismc: null}}
  held: {reference: {type: setpoint, position: [0.1, -0.1]}}
