"""Flight logs: recorder (writes the MCAP file, finished even on abort) and replay (reads it back,
``replay --check`` re-runs the controller from the logged table and settings).

May import: the standard library, mcap, and ``lpmav.errors``, ``lpmav.polygon``, ``lpmav.gains``,
``lpmav.onboard`` (the controller and its Command), ``lpmav.freespace`` (shapely: only inside the
function that measures clearances). Never scipy or shapely at import time, never
``plan``, ``sim``, ``plot`` or ``cli``: figures are drawn by ``lpmav.plot`` from what replay reads.
"""
