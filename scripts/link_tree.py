"""Build setuptools' strict editable link tree: every package file linked under its import name.

``build/__editable__.dualres-<version>-py3-none-any/dualres/data/contract.py`` links to
``dualres_data/contract.py``, and so on for every folder of ``[tool.setuptools.package-dir]``.
Plain ``mypy`` reads the packages there (``mypy_path`` in pyproject.toml), and an editor's
language server can too (add the folder to its extra paths). The tree is setuptools' own (PEP 660
``build_editable`` with ``editable_mode=strict``); the runtime install stays the default editable
one, which sees a new module without reinstalling. Rebuilt from scratch on every run.
"""

from __future__ import annotations

import contextlib
import io
import os
import sys
import tempfile
from pathlib import Path

from setuptools import build_meta

REPO = Path(__file__).resolve().parents[1]


def main() -> int:
    os.chdir(REPO)
    log = io.StringIO()  # setuptools reports every link; shown only when the build fails
    with tempfile.TemporaryDirectory() as wheel_dir:
        try:
            with contextlib.redirect_stdout(log), contextlib.redirect_stderr(log):
                build_meta.build_editable(wheel_dir, {"editable_mode": "strict"})
        except BaseException:
            print(log.getvalue(), file=sys.stderr)
            raise
    trees = sorted((REPO / "build").glob("__editable__.dualres-*"))
    print(f"link tree: {', '.join(str(t.relative_to(REPO)) for t in trees)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
