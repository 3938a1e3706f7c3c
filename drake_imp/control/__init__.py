"""The controller as a reusable Drake component: RobustImpedanceController, its typed
config, the pure math and its blocks. No YAML, no files, no URDF loading."""
