"""drake_imp: robust task-space impedance control (ISMC + DOB) on Drake's systems framework."""
__version__ = "0.1.0"
