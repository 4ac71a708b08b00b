"""Scenarios shipped with the package, read with importlib.resources.

paper.toml is the seed paper's flight (Tables 1 and 2).
"""
