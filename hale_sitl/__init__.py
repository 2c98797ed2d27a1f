"""hale-sitl: software-in-the-loop simulator of a very flexible HALE UAV.

The plant is the *complete model* of Tuzcu et al., "Stability and Control of
a High-Altitude, Long-Endurance UAV" (J. Guidance, Control, and Dynamics,
2007): rigid-body motion and wing bending/torsion in one set of equations.
"""

__version__ = "0.1.0"
