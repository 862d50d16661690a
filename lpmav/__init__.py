"""lpmav: output-feedback drone navigation from per-cell robust LPs, flown over MAVLink.

The Python API of interfaces.md::

    import lpmav
    table = lpmav.load_gains("office.gains.json")   # -> lpmav.GainTable; raises lpmav.GainsError
    ctl = lpmav.Controller(table, period_s=0.05)
    cmd = ctl.step({landmark_id: (d_east, d_north)}, velocity=None)   # -> lpmav.Command

Importing lpmav loads only the onboard path (no scipy, shapely or matplotlib).
"""
__version__ = "0.1.0"

from .onboard.control import Command, Controller, ControllerConfig
from .errors import (CellInfeasible, GainsError, LinkError, LogError, LpmavError,
                     MissionError, PlanInfeasible, SolverError, UsageError)
from .gains import CellGains, GainTable
from .gains import load as load_gains

__all__ = ["CellGains", "CellInfeasible", "Command", "Controller", "ControllerConfig",
           "GainTable", "GainsError",
           "LinkError", "LogError", "LpmavError", "MissionError", "PlanInfeasible",
           "SolverError", "UsageError", "__version__", "load_gains"]
