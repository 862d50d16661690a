"""A MAVLink mock autopilot (ArduPilot Copter and PX4 flavors) for tests and demos.

``python -m sitl_mock WORLD.yaml --link udpout:127.0.0.1:14550 [options]`` (``__main__``).

- MAVLink 2 (the environment variable is set here, before any pymavlink import), ardupilotmega
  dialect, system 1 / component 1 by default; only messages for its system id (or 0) are obeyed.
- Frames: the local NED frame is the world's mission frame: x = north = mission y, y = east =
  mission x, z = down = -altitude. Home is the start point, on the floor (altitude 0).
- Time: vehicle time starts at 0 when the loop starts and runs ``--speedup`` times the wall clock,
  in 10 ms physics steps; every rate, timeout and ``time_boot_ms``/``time_usec`` is vehicle time.
  ``--latency``/``--loss`` are network faults on the wall clock, per packet, both ways.
- Fixes (``fixes.py``): for each landmark of the cell holding the true position (the nearest cell
  when outside all) and of the cells sharing an edge with it (or every landmark within
  ``--range``), one ``LANDING_TARGET`` per frame at ``--fix-rate`` (20 Hz), while the altitude is
  at least ``--fix-min-alt`` (0.3 m), from the mock's own world, with ``--noise``/``--dropout``.
- Truth (``truth.py``): ``t,east,north,up,v_east,v_north,v_up,armed,mode,yaw_deg,cell`` per step.
- Test faults (``faults.py``), all off by default, timed in vehicle seconds since takeoff (the
  first step at which the armed vehicle is off the floor): ``--fix-blackout T,DUR`` sends no
  ``LANDING_TARGET`` during ``[T, T+DUR)``; ``--link-cut T,DUR`` drops every packet both ways
  during it; ``--pilot-mode T,MODE`` flips the "RC mode switch" at T (the flavor's STATUSTEXT and
  heartbeat ``custom_mode``, no ``COMMAND_ACK``; MODE is a mode name or label, e.g. LOITER, POSCTL,
  HOLD); ``--deny-arm`` refuses every arming request as the flavor refuses a failed pre-arm check
  (ArduPilot ``MAV_RESULT_FAILED`` "PreArm: Hardware safety switch"; PX4
  ``MAV_RESULT_TEMPORARILY_REJECTED`` "Preflight Fail: Press safety button first").
"""
import os

os.environ["MAVLINK20"] = "1"
