"""The output protocol every command follows, and the helpers that run its work.

Owns: ``atomic`` (lock, write under a temporary name, rename; SHA-256), ``_fault_hook`` (the
fault-injection hook of the reliability tests), ``freshness`` (is this output up to date: source
identities, input digests, the hash cache) and ``parallel`` (one map over a local pool or Ray).
May import: the top level of ``dualres.data`` (``errors``) only.
"""
