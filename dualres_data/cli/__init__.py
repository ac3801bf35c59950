"""What every dualres command shares: the argument vocabulary and which logs the arguments name.

Owns: ``args`` (one spelling per shared option: docs/cli.md) and ``inputs`` (files, directories
and globs -> logs; logs -> their sidecars).
May import: the top level of ``dualres.data`` and every sub-package above.
"""
