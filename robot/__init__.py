"""Controller, selection, mutation and the mEDEA state machine (core), and the robot node."""
