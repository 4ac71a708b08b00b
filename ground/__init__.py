"""The ground monitor: joins fixes with truth, routes GCS traffic, stores, reports.

Sans-I/O (:mod:`ground.core.monitor`, :mod:`ground.core.node`) plus the store
(:mod:`ground.core.store`), the summary and plots (:mod:`ground.outputs.report`) and the
glue a shell drives (:mod:`ground.service`). It imports nothing of the
emulator but its geodesy.
"""
