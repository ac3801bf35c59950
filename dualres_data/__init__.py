"""dualres: the shared library (log contract, MCAP I/O, episodes, vision, segmentation, shards, simulator)."""

__version__ = "0.1.0"
