"""The offline planner: a checked Mission in, a GainTable out (``planner.plan``).

mapcheck (shapely checks of the map) -> geometry (cells, goal split, landmark ids) -> route
(cell graph) -> lp (one cell's robust LP, lp.md) on highs (HiGHS and its status table), lpdiag
(why a cell is infeasible), parallel (cells in worker processes) -> planner (plan()).
May import: the standard library, numpy, scipy, shapely, highspy, and ``lpmav.errors``,
``lpmav.polygon``, ``lpmav.freespace``, ``lpmav.rates``, ``lpmav.mission``, ``lpmav.gains``.
Never ``onboard``, ``log``, ``sim`` or ``cli``; the onboard code never imports this package.
"""
