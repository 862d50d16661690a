"""Closed-loop simulation: closedloop (the controller on a nominal or deformed world, seeded, no
I/O) and simlog (a simulated run written as a flight log).

May import: everything below it: ``lpmav.errors``, ``polygon``, ``freespace`` (the free space it
judges in), ``rates``, ``mission``, ``gains``, ``plan`` (to build a deformed world's cells),
``onboard`` (the one control law) and ``log`` (the recorder). Never ``plot`` or ``cli``.
"""
