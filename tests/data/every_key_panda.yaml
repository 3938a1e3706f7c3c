# yaml-language-server: $schema=../../drake_imp/schemas/scenario.schema.json
# The corpus base (tests/test_corpus.py): the Panda of example-robot-data with the keys of
# published arms, actuators and contact.
name: every_key_panda
duration: 0.5
robot:
  urdf: package://example-robot-data/robots/panda_description/urdf/panda_collision.urdf
  end_effector_frame: panda_hand
  gravity: [0.0, 0.0, -9.81]
  base_pose: {position: [0.0, 0.0, 0.0], rpy: [0.0, 0.0, 0.0]}
  locked_joints: {panda_finger_joint1: 0.0, panda_finger_joint2: 0.0}
  joint_limits: {panda_joint7: {lower: -2.8, upper: 2.8, velocity: 2.5, effort: 11.0}}
  initial_positions: [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]
  effort_limits: urdf
  tool: {frame: panda_hand, radius: 0.05,
         contact: {model: rigid_hydroelastic, resolution_hint: 0.01, friction: 0.1,
                   stiffness: 1.0e9, dissipation: 2.0}}
  ft_sensor: {noise_std: [0.1], seed: 2, time_constant: 0.002}
  collision: links
  link_contact: {model: point, stiffness: 1.0e6, dissipation: 2.0, friction: 0.2}
plant_config: {time_step: 0.001, contact_model: hydroelastic_with_fallback,
               discrete_contact_approximation: lagged}
environment:
  - {name: table, shape: box, size: [0.6, 0.6, 0.1], pose: {position: [0.5, 0.0, 0.1], rpy: [0.0, 0.0, 0.0]},
     contact: {model: hydroelastic, hydroelastic_modulus: 1.0e6, stiffness: 1.0e5,
               dissipation: 2.0, friction: 0.1}}
  - {name: ball, shape: sphere, radius: 0.05, pose: {position: [0.0, 0.6, 0.3], rpy: [0.0, 0.0, 0.0]},
     contact: {model: hydroelastic, hydroelastic_modulus: 1.0e6, resolution_hint: 0.02}}
  - {name: post, shape: cylinder, radius: 0.03, length: 0.4, pose: {position: [0.0, -0.6, 0.2], rpy: [0.0, 0.0, 0.0]}}
  - {name: floor, shape: halfspace, pose: {position: [0.0, 0.0, -0.5], rpy: [0.0, 0.0, 0.0]},
     contact: {model: hydroelastic, hydroelastic_modulus: 1.0e6, slab_thickness: 0.1}}
  - {name: block, shape: box, size: [0.1, 0.1, 0.1], pose: {position: [0.0, 0.8, 0.3], rpy: [0.0, 0.0, 0.0]},
     contact: {model: point, relaxation_time: 0.1}}
controller:
  task_axes: [x, y, z]
  nullspace: {natural_frequency: 20.0, damping_ratio: 1.0, dob_time_constant: 0.005}
  impedance: {stiffness: [400.0], damping: [40.0], damping_ratio: 1.0, frame: {rpy: [0.1, 0.2, 0.3]}, inertia: [2.0, 2.0, 2.0]}
  dob: {time_constant: 0.005}
  ismc: {d_max: 10.0, boundary_layer: 0.05}
  torque_limits: urdf
  anti_windup: {dob: true, ismc: freeze}
  external_force: {dob: true, ismc: true}
  limits: {position_margin: 0.1, natural_frequency: 20.0, velocity_fraction: 0.8,
           velocity_damping: 50.0, task_error: [0.05, 0.05, 0.05]}
reference: {type: minimum_jerk, start: [0.307, 0.0, 0.590], goal: [0.45, 0.0, 0.35],
            start_time: 0.1, end_time: 0.4}
disturbance: {type: sinusoid, amplitude: [8.7, 8.7, 8.7, 8.7, 1.2, 1.2, 1.2], angular_frequency: 2.0}
command_fault: {type: pulse, value: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.5], start: 0.1, stop: 0.2}
baseline: nominal
cases:
  nominal: {disturbance: null}
  proposed: {}
