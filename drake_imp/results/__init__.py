"""Analysis: Result, file writing (one atomic writer), metrics and figures. Plain numpy and
matplotlib: no Drake, no simulation."""
