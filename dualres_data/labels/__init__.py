"""The per-step labels of a log and their files: fast/slow, failure/recovery, sidecars.

Owns: ``segmentation`` (speeds, the GMM, thresholds, action shifts, pose-delta actions),
``annotation`` (the labels of one log), ``windows`` (+ ``_windows_file``, ``_retreat``: the
failure/recovery windows from three sources) and ``sidecar`` (``<log>.annot.mcap``: reading,
writing, does it belong to this log).
May import: the top level of ``dualres.data``, ``protocol/`` and ``io/``.
"""
