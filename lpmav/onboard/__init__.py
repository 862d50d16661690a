"""The onboard path: landmark fixes in, velocity setpoints out over MAVLink (``fly.Flight``).

frames (ENU <-> NED), control (the control law, fixes -> Command), fixgate (which fixes to
believe), link (MAVLink decode/encode and the connection), vehicle (telemetry filters), autopilot
(per-flavor start/stop sequences), approach, watchdog, monitor, loopstats, and fly (the rate loop).
May import: the standard library, pymavlink, and ``lpmav.errors``, ``lpmav.polygon``,
``lpmav.gains``. Never scipy or shapely (a test checks), never ``plan``, ``log``, ``sim``, ``cli``:
the loop talks to a Recorder protocol, ``lpmav.log`` implements it.
"""
