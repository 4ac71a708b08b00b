"""The processes of a run: the UAV, ground and `tsitl up` entry points, their
supervision, lifetime and tools."""
