"""Cooperative positioning of the whole formation from the ranges between its UAVs.

:mod:`~emulator.coop.network` is the measurement model, the estimator protocols
and the Fisher information; each estimator is one file: covariance intersection
(:mod:`~emulator.coop.ci`, the formation's and each member's own), the
centralised smoother (:mod:`~emulator.coop.smoother`) and a member's dead
reckoning (:mod:`~emulator.coop.dead_reckoning`). The one registry
(emulator.fix.registry) names them.
"""
