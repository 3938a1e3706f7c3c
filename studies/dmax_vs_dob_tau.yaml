# yaml-language-server: $schema=../drake_imp/schemas/study.schema.json
# Accuracy against chatter on the paper's experiment: d_max x DOB time constant x boundary
# layer, for the proposed controller (and the nominal baseline it is measured against).
name: dmax_vs_dob_tau
scenario: ../scenarios/paper_fig2_3.yaml
cases: [proposed]
duration: 4.0
grid:
  controller.ismc.d_max: [10.0, 25.0, 50.0, 92.0]
  controller.dob.time_constant: [0.002, 0.005, 0.01]
  controller.ismc.boundary_layer: [0.0, 0.1]
