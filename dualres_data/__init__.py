"""dualres.data: the library every tool shares, grouped by what it holds.

The top level is the vocabulary every sub-package uses and may import: ``errors`` (the one
exception family), ``contract`` (topics, schemas, units of a log), ``records`` (the plain records a
log reads into), ``paths`` (paths as outputs record them) and ``jsontypes`` (the JSON alias for
documents whose shape is open). The sub-packages, lowest first; each
may import the top level and the ones before it, never a tool (docs/architecture.md):

- ``protocol/``: atomic outputs, locks, SHA-256, "is this output up to date", the process map;
- ``io/``: MCAP reading and writing, ROS 2 ingest and topic maps, the episode step grid;
- ``vision/``: crops, resizes and the gaze -> network input rule;
- ``labels/``: fast/slow segmentation, failure/recovery windows, the annotation sidecars;
- ``shards/``: the training-shard format (columns, variants, manifest, files, the dataloader);
- ``validate/``: checks of a log or an export directory against its contract;
- ``cli/``: what every command shares (the argument vocabulary, which logs the arguments name).
"""

from dualres import __version__

__all__ = ["__version__"]
