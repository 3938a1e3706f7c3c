# yaml-language-server: $schema=../drake_imp/schemas/scenario.schema.json
# A task that needs a joint past its limit. The UR5 of ur5_6d.yaml (a 6-D task on 6 joints:
# no null space) draws its 8 cm circle, but shoulder_pan_joint may only reach 0.04 rad (say a
# cable or a fixture; the circle needs 0.068). Unguarded, the joint runs into its stop: the
# plain impedance loses 16.6 mm there, and the DOB and the ISMC, which take the stop for a
# disturbance, wind up (the DOB's estimate to 838 m/s^2, 1837 N m) and are 9.6 mm off at 4 s.
# Guarded (controller.limits, its hold on): inside its margin the joint is held, the task
# yields on the axis that joint moves (y, said once), the torque stays smooth, and the robust
# parts, told what the held command applies, are back on the circle (0.018 mm at 4 s).
# No disturbance here: see docs/driver.md for ur5_6d's.
name: ur5_pan_limit
duration: 4.0
robot:
  urdf: package://example-robot-data/robots/ur_description/urdf/ur5_robot.urdf
  end_effector_frame: tool0
  gravity: [0.0, 0.0, -9.81]
  joint_limits: {shoulder_pan_joint: {upper: 0.04}}
  initial_positions: [0.0, -1.2, 1.5, -1.9, -1.5708, 0.0]
controller:
  task_axes: [x, y, z, rx, ry, rz]
  nullspace: {natural_frequency: 20.0, damping_ratio: 1.0}
  dob: {time_constant: 0.005}
  ismc: {d_max: 10.0, boundary_layer: 0.05}
reference:
  type: lissajous
  amplitude: [0.04, 0.04, 0.0]
  angular_frequency: [3.141592653589793, 3.141592653589793, 0.0]
  phase: [1.5707963267948966, 0.0, 0.0]
  center: [0.58574555, 0.1091497, 0.28985664]
disturbance: null
baseline: nominal
cases:
  nominal:          {controller: {dob: null, ismc: null}}
  proposed:         {}
  nominal_guarded:  {controller: {dob: null, ismc: null, limits: {position_margin: 0.03}}}
  proposed_guarded: {controller: {limits: {position_margin: 0.03}}}
