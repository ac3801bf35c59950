"""dualres.data: the shared library (log contract, MCAP I/O, episodes, vision, segmentation, shards)."""

from dualres import __version__

__all__ = ["__version__"]
