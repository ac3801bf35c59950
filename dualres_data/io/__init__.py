"""Logs in and out: MCAP reading and writing, ROS 2 ingest, the episode step grid.

Owns: ``reader`` (+ ``_chunks``, ``_summary``, ``_convert``, ``_json_decoder``), ``writer``,
``ros2`` and ``topic_map`` (which topic plays which role in a ROS 2 bag), and ``episode`` (every
stream aligned to the stereo frame pairs). MCAP is opened here (and by ``labels.sidecar``) only.
May import: the top level of ``dualres.data`` and ``protocol/``.
"""
