"""Trained models on disk: one versioned torch file per model, written atomically.

A file is a dict with ``format`` (what kind of model), ``version`` (of that layout) and whatever
the model keeps. Reading checks both before anything is built from it, so a missing, damaged,
foreign or other-version file fails with one clear error saying which, and what to do; a model
being saved never leaves a half-written file where a good one was.
"""

from __future__ import annotations

from pathlib import Path

from osf_common.atomic import atomic_write


def write_model_file(path: str | Path, kind: str, version: int, content: dict) -> None:
    import torch

    atomic_write(path, lambda f: torch.save({"format": kind, "version": version, **content}, f))


def read_model_file(path: str | Path, kind: str, version: int, what: str, train_hint: str,
                    error: type[Exception]) -> dict:
    """The file's dict, or ``error`` naming the problem (``what``: e.g. "KiloOSF model";
    ``train_hint``: the command that makes one)."""
    import torch

    path = Path(path)
    if not path.is_file():
        raise error(f"{what} file {path} does not exist; train it with {train_hint}")
    try:
        doc = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # torch raises many kinds on a damaged file
        raise error(f"{what} file {path} is corrupt or not a model "
                    f"({type(err).__name__}: {err})") from None
    if not isinstance(doc, dict) or doc.get("format") != kind:
        raise error(f"{path} is not a {what} file")
    if doc.get("version") != version:
        raise error(f"{path} is a version {doc.get('version')} {what} file; this code reads "
                    f"version {version}: retrain it with {train_hint}")
    return doc
