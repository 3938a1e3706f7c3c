# yaml-language-server: $schema=../drake_imp/schemas/study.schema.json
# driver_margin on the Panda circle behind libfranka's rate limit (1000 N m/s): max deviation
# from the same-driver nominal and the command's torque rate against the command delay and
# the torque filter's cutoff, for impedance, DOB, the product's proposed setting and the
# driver-aware proposed controller (docs/driver.md). Needs example-robot-data.
name: driver_margin_panda
scenario: ../scenarios/panda_circle_franka.yaml
cases: [impedance, dob, proposed, proposed_aware]
duration: 3.0
grid:
  robot.driver.command_delay: [0, 1, 2, 3, 4, 5]
  robot.driver.torque_filter_hz: [100.0, 300.0, 1000.0]
