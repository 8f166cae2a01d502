"""Datasets as folders of resumable shards.

A dataset folder holds ``manifest.json`` (what kind of data, its format version, and the exact
settings that made it) and ``shard_00000.npz``, ``shard_00001.npz``, ... (plain numpy arrays, no
pickles). Shard ``i`` depends only on the settings and ``i``, so an interrupted run resumes by
making the shards that are missing or unreadable, and the result is the same as an uninterrupted
run. Shards are written to a temporary file and renamed, so a shard that exists is complete.
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np

from osf_common.atomic import atomic_write

FORMAT_VERSION = 1


class DatasetError(RuntimeError):
    """A dataset folder that cannot be used as asked; the text says why and what to do."""


def shard_path(folder: Path, index: int) -> Path:
    return Path(folder) / f"shard_{index:05d}.npz"


def open_dataset(folder: Path, kind: str, settings: dict, overwrite: bool = False) -> None:
    """Create ``folder`` for ``settings`` or check that it was made with exactly these."""
    folder = Path(folder)
    manifest = folder / "manifest.json"
    wanted = {"kind": kind, "format_version": FORMAT_VERSION, "settings": settings}
    if manifest.exists() and not overwrite:
        try:
            found = json.loads(manifest.read_text())
        except json.JSONDecodeError as err:
            raise DatasetError(f"{manifest} is not valid JSON ({err}); remove the folder or "
                               f"pass --overwrite") from None
        if found != json.loads(json.dumps(wanted)):
            diff = sorted(k for k in set(found.get("settings", {})) | set(settings)
                          if found.get("settings", {}).get(k) != json.loads(
                              json.dumps(settings)).get(k))
            raise DatasetError(
                f"{folder} holds a {found.get('kind')} dataset made with other settings "
                f"(differing: {', '.join(diff) or 'kind/format'}); choose another --out or "
                f"pass --overwrite")
        return
    folder.mkdir(parents=True, exist_ok=True)
    if overwrite:
        for old in folder.glob("shard_*.npz"):
            old.unlink()
    atomic_write(manifest, lambda f: f.write(json.dumps(wanted, indent=2).encode()))


def read_manifest(folder: Path) -> dict:
    manifest = Path(folder) / "manifest.json"
    if not manifest.is_file():
        raise DatasetError(f"{folder} is not a dataset: it has no manifest.json")
    return json.loads(manifest.read_text())


def shard_is_complete(path: Path) -> bool:
    if not path.is_file():
        return False
    try:
        with zipfile.ZipFile(path) as z:
            return z.testzip() is None
    except (zipfile.BadZipFile, OSError):
        return False


def write_shard(path: Path, arrays: dict[str, np.ndarray]) -> None:
    atomic_write(path, lambda f: np.savez(f, **arrays))


def read_shard(path: Path) -> dict[str, np.ndarray]:
    try:
        with np.load(path, allow_pickle=False) as data:
            return {k: data[k] for k in data.files}
    except (OSError, ValueError, zipfile.BadZipFile) as err:
        raise DatasetError(f"shard {path} is unreadable ({err}); delete it and rerun the "
                           f"generator to remake it") from None


def read_dataset(folder: Path, kind: str) -> tuple[dict, list[dict[str, np.ndarray]]]:
    """The manifest and every shard of a finished dataset of ``kind``, in order."""
    manifest = read_manifest(folder)
    if manifest.get("kind") != kind:
        raise DatasetError(f"{folder} holds {manifest.get('kind')!r} data, not {kind!r}")
    if manifest.get("format_version") != FORMAT_VERSION:
        raise DatasetError(f"{folder} has format_version {manifest.get('format_version')}, "
                           f"this code reads {FORMAT_VERSION}")
    paths = sorted(Path(folder).glob("shard_*.npz"))
    if not paths:
        raise DatasetError(f"{folder} has no shards yet; run its generator")
    return manifest, [read_shard(p) for p in paths]

