"""Layer 0 helpers every layer may use: file containers, NNLS, colour, metrics, outputs.

Nothing here knows about BRDFs or captures; the modules are plain functions on numpy arrays.
"""
