"""dualres-export: annotated logs -> training shards (docs/export.md).

A tool: it may import ``dualres.data`` only, never another tool.
"""
