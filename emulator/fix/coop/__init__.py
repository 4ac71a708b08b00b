"""Cooperative positioning of the whole formation from the ranges between its UAVs.

:mod:`~emulator.fix.coop.network` is the measurement model, the estimator protocols
and the Fisher information; each estimator is one file: covariance intersection
(:mod:`~emulator.fix.coop.ci`, the formation's and each member's own), the
centralised smoother (:mod:`~emulator.fix.coop.smoother`) and a member's dead
reckoning (:mod:`~emulator.fix.coop.dead_reckoning`). The one registry
(emulator.fix.registry) names them.
"""
