"""The version, in this one place: setuptools reads it for the package metadata
(``[tool.setuptools.dynamic]`` in pyproject.toml), so ``importlib.metadata.version`` agrees.
A module of its own, at the bottom of the import graph: the manifest's provenance and the
CLI's ``--version`` read it without importing the package root."""

__version__ = "0.1.0"
