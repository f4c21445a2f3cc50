"""Setpoint sources of the executor: the path clock, tables, point-to-point moves."""
