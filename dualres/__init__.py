"""dualres: one import namespace for the toolkit's packages.

The folders at the top of the repository install under it (``pyproject.toml``, package-dir):
``dualres.data`` (``dualres_data/``, the shared library), ``dualres.sim`` (``sim/``, the MuJoCo
simulator), ``dualres.annotate``, ``dualres.train`` and ``dualres.viz`` (the tools).
"""

__version__ = "0.1.0"
