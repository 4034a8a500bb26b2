"""What lanegraph ships as package data: the checkpoint ``lanegraph demo`` runs (``synthetic.json`` +
``synthetic.safetensors``) with its training configs and logs (README.md here has its lineage).

Found through :mod:`importlib.resources`, never through a path into the repository, so an installed
(non-editable) lanegraph finds it from any folder.
"""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path

from lanegraph.errors import InputError


def shipped_checkpoint() -> Path:
    """The shipped checkpoint's ``synthetic.json`` (its ``synthetic.safetensors`` lies beside it)."""
    path = files(__name__) / "synthetic.json"
    # A checkpoint is read as two files on disk; a package inside a zip archive has none to give.
    if not isinstance(path, Path):
        raise InputError(f"the shipped checkpoint is inside an archive ({path}); install lanegraph unpacked, "
                         "or pass --checkpoint")
    return path
