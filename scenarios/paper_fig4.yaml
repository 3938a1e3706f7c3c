# yaml-language-server: $schema=../drake_imp/schemas/scenario.schema.json
# The paper's Fig. 4: fixed goal (2.5, 2.5) from the octagon start (a 3.5 m step), under
# 150 sin(t) N m at all joints. The DOB lets the ISMC gain be only d_max = 25 m/s^2.
name: paper_fig4
duration: 10.0                       # s
robot:
  urdf: models/planar_8link.urdf
  end_effector_frame: ee
  gravity: [0.0, -9.81, 0.0]
  initial_positions: [-2.748893571891069, 0.7853981633974483, 0.7853981633974483, 0.7853981633974483,
                      0.7853981633974483, 0.7853981633974483, 0.7853981633974483, 0.7853981633974483]
plant_config: {time_step: 0.001, use_sampled_output_ports: false}
controller:
  period: 0.001
  task_axes: [x, y]
  impedance: {stiffness: 400.0, damping: 40.0}
  nullspace: {stiffness: 100.0, damping: 20.0, dob_time_constant: 0.005}
  dob: {time_constant: 0.005}
  ismc: {d_max: 25.0}
reference: {type: setpoint, position: [2.5, 2.5]}
disturbance: {type: sinusoid, amplitude: 150.0, angular_frequency: 1.0}
baseline: nominal
cases:
  nominal:   {disturbance: null, controller: {dob: null, ismc: null, nullspace: {dob_time_constant: null}}}
  impedance: {controller: {dob: null, ismc: null, nullspace: {dob_time_constant: null}}}
  ismc:      {controller: {dob: null, ismc: {d_max: 1000.0}}}
  proposed:  {}
