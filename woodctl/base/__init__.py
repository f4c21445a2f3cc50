"""Foundations defined once (standard library only).

Input and output files, the number parser, the tolerances of the exact checks, the method names, start-up.
"""
