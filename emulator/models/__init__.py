"""The sensors' error models: read by the devices that emulate them, the estimators that
model them and the bounds that hold the estimators to them (one definition each)."""
