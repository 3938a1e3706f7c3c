# yaml-language-server: $schema=../drake_imp/schemas/study.schema.json
# How much driver the robust parts stand, on the paper's arm: max deviation from the
# same-driver nominal and the command's torque rate against the command delay (0-5 periods)
# and the torque filter's cutoff, for the DOB, the perfect-robot proposed setting and the
# driver-aware proposed controller (docs/driver.md; plain impedance diverges under this
# disturbance behind a driver). The Panda: driver_margin_panda.yaml.
name: driver_margin
scenario: ../scenarios/paper_driver.yaml
cases: [dob, proposed_bl, proposed_aware]
duration: 5.0
grid:
  robot.driver.command_delay: [0, 1, 2, 3, 4, 5]
  robot.driver.torque_filter_hz: [100.0, 300.0, 1000.0]
