"""Flights against real autopilots (ArduCopter SITL, PX4 SIH) from ../shared/sitl."""
