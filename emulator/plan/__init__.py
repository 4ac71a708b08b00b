"""The run's layout: the scenario file composed of its consumers' configurations.

A layer above emulator.devices and emulator.fix (whose configurations it
composes) and below the nodes that fly it.
"""
