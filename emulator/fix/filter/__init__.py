"""The leader's tracking filter: the EKF's model (:mod:`~emulator.fix.filter.ekf`) and the
registered method that steps it frame by frame (:mod:`~emulator.fix.filter.ekf_estimator`)."""
