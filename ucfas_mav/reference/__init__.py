"""Reference: trajectories and the flight plan built from them.

Import rule: ``reference`` imports only :mod:`ucfas_mav.core`.
"""
