"""The ground monitor: joins fixes with truth, routes GCS traffic, stores, reports.

Sans-I/O (:mod:`ground.monitor`, :mod:`ground.node`) plus the store
(:mod:`ground.store`), the summary and plots (:mod:`ground.report`) and the
glue a shell drives (:mod:`ground.service`). It imports nothing of the
emulator but its geodesy.
"""
