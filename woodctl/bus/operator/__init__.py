"""Operator controls of the executor: hold, resume, override, the terminal, jog."""
