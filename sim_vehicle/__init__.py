"""sim_vehicle: a software-in-the-loop quadrotor that speaks MAVLink 2 like a PX4 autopilot.

It does not import the controller: it is the other end of the link.
"""

__version__ = "0.1.0"
