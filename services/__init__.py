"""lostcargo services: one sub-package per process, plus the shared runtime in ``common``."""

__version__ = "0.1.0"
