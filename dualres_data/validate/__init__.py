"""Checks against the contract, gathering every problem before reporting.

Owns: ``logs`` (one log against the log contract, + ``_report``: what is reported) and
``exports`` (an export directory against its manifest). The command is ``dualres.validate``.
May import: the top level of ``dualres.data``, ``io/``, ``vision/`` and ``shards/``.
"""
