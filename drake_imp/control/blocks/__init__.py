"""The controller's LeafSystems and small C++ diagrams (task model, impedance law, DOB,
ISMC, actuator, torque limits, force awareness, switches); their math is in control_math."""
