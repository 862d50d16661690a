"""A MAVLink mock autopilot (ArduPilot Copter and PX4 flavors) for tests and demos."""
