"""The run's plan: the scenario file composed of its consumers' configurations.

A layer above emulator.devices and emulator.fix (whose configurations it
composes) and below the nodes that fly it.
"""
