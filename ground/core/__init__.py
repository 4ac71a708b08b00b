"""The ground's core, sans-I/O: the node, the monitor that joins fixes with truth, the
store, the telemetry log and the runtime faults it saw."""
