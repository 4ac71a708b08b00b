"""Showing a run: the live view's server and a finished run's scene."""
