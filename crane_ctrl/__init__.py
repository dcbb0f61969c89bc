"""crane-hinf runtime: nonlinear H-infinity control of a two-cable 3-DOF crane.

Reads the generated model in ``generated/``; never imports SymPy.
"""

__version__ = "0.1.0"
