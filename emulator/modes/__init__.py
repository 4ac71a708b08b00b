"""The ways to fly a run without its processes: simulate (in memory), replay (a
recording), verify (the digests)."""
