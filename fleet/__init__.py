"""fleet: communication-aware deployment of robot teams.

Pure planning core (scenario, grid, signal, fmm, planning, simulate, metrics) after
Marchukov & Montano, "Communication-aware planning for robot teams deployment".
"""

__version__ = "0.1.0"
