# yaml-language-server: $schema=../drake_imp/schemas/scenario.schema.json
# TALOS humanoid of example-robot-data (talos_reduced.urdf, unmodified: its floating base is
# welded at base_pose, its mimic tags on fixed gripper joints are dropped with a notice).
# 32 joints; the task is the left hand's position (3 axes), so torso, legs, head, the right
# arm and the grippers (29 DOF) are all in the null space. A 2 cm step of the hand along x,
# with a joint disturbance of 5 % of every URDF effort limit (sin 3t) that the controller
# never sees. Needs `pip install example-robot-data`.
name: talos_left_hand
duration: 1.0
robot:
  urdf: package://example-robot-data/robots/talos_data/robots/talos_reduced.urdf
  end_effector_frame: gripper_left_base_link
  gravity: [0.0, 0.0, -9.81]
  # Away from the joint limits (several joints have a limit at 0); joints not named start at 0.
  initial_positions: {arm_left_1_joint: 0.2, arm_left_2_joint: 0.4, arm_left_4_joint: -1.2,
                      arm_right_2_joint: -0.4, arm_right_4_joint: -1.2,
                      gripper_left_joint: -0.5, gripper_right_joint: -0.5,
                      leg_left_4_joint: 0.3, leg_right_4_joint: 0.3}
controller:
  task_axes: [x, y, z]
  nullspace: {natural_frequency: 5.0, dob_time_constant: 0.005}
  dob: {time_constant: 0.002}
  ismc: {d_max: 50.0, boundary_layer: 0.1}
# Left hand at q0: (0.283547, 0.521502, -0.036764) m; the goal is 2 cm further along x.
reference: {type: setpoint, position: [0.30354707, 0.52150226, -0.03676389]}
disturbance:
  type: sinusoid
  angular_frequency: 3.0
  amplitude: {torso_1_joint: 3.9, torso_2_joint: 3.9, head_1_joint: 0.4, head_2_joint: 0.2,
              arm_left_1_joint: 2.232, arm_left_2_joint: 1.116, arm_left_3_joint: 0.893,
              arm_left_4_joint: 0.893, arm_left_5_joint: 0.15, arm_left_6_joint: 0.33,
              arm_left_7_joint: 0.33, gripper_left_joint: 0.05, arm_right_1_joint: 2.232,
              arm_right_2_joint: 1.116, arm_right_3_joint: 0.893, arm_right_4_joint: 0.893,
              arm_right_5_joint: 0.15, arm_right_6_joint: 0.33, arm_right_7_joint: 0.33,
              gripper_right_joint: 0.05, leg_left_1_joint: 5.0, leg_left_2_joint: 8.0,
              leg_left_3_joint: 8.0, leg_left_4_joint: 15.0, leg_left_5_joint: 8.0,
              leg_left_6_joint: 5.0, leg_right_1_joint: 5.0, leg_right_2_joint: 8.0,
              leg_right_3_joint: 8.0, leg_right_4_joint: 15.0, leg_right_5_joint: 8.0,
              leg_right_6_joint: 5.0}
baseline: nominal
cases:
  nominal:   {disturbance: null, controller: {dob: null, ismc: null}}
  impedance: {controller: {dob: null, ismc: null}}
  proposed:  {}
  proposed_6d: {controller: {task_axes: [x, y, z, rx, ry, rz]}}
  nominal_6d:  {disturbance: null, controller: {task_axes: [x, y, z, rx, ry, rz], dob: null, ismc: null}}
