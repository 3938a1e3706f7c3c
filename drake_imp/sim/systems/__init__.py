"""Plant-side systems the controller never sees: disturbances, joint friction, the F/T
sensor and the per-object contact forces."""
