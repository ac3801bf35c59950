"""Run mypy on the packages under their installed names (``dualres.data``, ``dualres.train``, ...).

mypy names a file by its folder (``dualres_data/contract.py`` is ``dualres_data.contract``) and
cannot see the editable install's import hook, so plain ``mypy`` would not resolve
``from dualres.data.contract import ...``. This script reads the files and settings of
``[tool.mypy]`` as mypy does, renames each module by ``[tool.setuptools.package-dir]``
(``dualres_data.contract`` -> ``dualres.data.contract``) and runs the same build: errors point at
the files in this repository. Usage: ``python scripts/typecheck.py [mypy options] [files]``.
"""

from __future__ import annotations

import sys
import tomllib
from pathlib import Path

from mypy import build
from mypy.errors import CompileError
from mypy.fscache import FileSystemCache
from mypy.main import process_options
from mypy.modulefinder import BuildSource

REPO = Path(__file__).resolve().parents[1]


def installed_names() -> dict[str, str]:
    """Folder -> import name, from pyproject's package-dir (``"dualres_data" -> "dualres.data"``)."""
    setuptools = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]
    return {folder: name for name, folder in setuptools["package-dir"].items()}


def rename(source: BuildSource, names: dict[str, str]) -> BuildSource:
    top, dot, rest = source.module.partition(".")
    module = names[top] + dot + rest if top in names else source.module
    return BuildSource(source.path, module, source.text, source.base_dir, source.followed)


def main(args: list[str]) -> int:
    fscache = FileSystemCache()
    sources, options = process_options(args, fscache=fscache)
    names = installed_names()
    sources = [rename(s, names) for s in sources]
    messages: list[str] = []

    def report(_file: str | None, new: list[str], serious: bool) -> None:
        messages.extend(new)
        for line in new:
            print(line, file=sys.stderr if serious else sys.stdout)

    try:
        build.build(sources, options, None, report, fscache, sys.stdout, sys.stderr)
    except CompileError as e:
        if not messages:
            print("\n".join(e.messages), file=sys.stderr)
        return 2
    errors = [m for m in messages if ": error:" in m]
    if errors:
        files = {m.split(":", 1)[0] for m in errors}
        print(f"Found {len(errors)} errors in {len(files)} files (checked {len(sources)} files)")
        return 1
    print(f"Success: no issues found in {len(sources)} source files (as dualres.*)")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
