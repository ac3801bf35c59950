"""The training-shard format, in one home: columns, variants, the manifest, the files, the reader.

Owns: ``columns`` (the vocabulary of column names, per-sample shapes and sizes), ``variants``
(which images a sample holds, the Arrow schema), ``manifest`` (``manifest.json``: one type, one
loader), ``files`` (the shard writer, the checks against the manifest, the partial directory)
and ``dataset`` (the torch dataloader over an export directory; torch is imported there only).
May import: the top level of ``dualres.data``, ``protocol/`` and ``vision/``.
"""
