"""Devices: clocks, the radio channel, sensors and runtime fault state."""
