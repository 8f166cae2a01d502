"""Trained models shipped with the project, so that a first ``make demo`` need not train.

``weights/`` (installed to share/osf_bringup/weights) holds model files made by the project's
own training scripts and a ``MANIFEST.json`` saying, per file, what it is, the command that
remakes it, the commit it was trained at, its held-out report and its SHA-256. A shipped model
goes into the cache only where the cache has no usable model of its own (a model the user
trained is never replaced), and only when its checksum matches and this code reads its file
version; otherwise it is reported and skipped, and the caller trains as it would without it.
``tools/ship_weights.py`` writes the folder from the cache.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from osf_common.atomic import atomic_write
from osf_perception.kiloosf.model import KiloOSF, ModelFileError
from osf_perception.kiloosf.model import model_path as kiloosf_path
from osf_planner.propnet.model import DynamicsFileError, PropNetDynamics
from osf_planner.propnet.model import model_path as dynamics_path

MANIFEST = "MANIFEST.json"
KINDS = ("kiloosf", "dynamics")


@dataclass(frozen=True)
class ShippedModel:
    """One entry of the manifest."""

    file: str
    kind: str            # kiloosf or dynamics
    preset: str
    sha256: str
    object: str = ""     # kiloosf: the catalogue name

    def cache_path(self, cache: Path) -> Path:
        if self.kind == "kiloosf":
            return kiloosf_path(cache, self.object, self.preset)
        return dynamics_path(cache, self.preset)

    def check(self, path: Path) -> None:
        """Loads ``path`` as this model; ModelFileError / DynamicsFileError say why not."""
        if self.kind == "kiloosf":
            KiloOSF.load(path, self.object)
        else:
            PropNetDynamics.load(path)


def sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def read_manifest(weights_dir: Path) -> list[ShippedModel]:
    """The manifest's models; ValueError naming the file and the bad entry."""
    path = Path(weights_dir) / MANIFEST
    try:
        doc = json.loads(path.read_text())
        models = [ShippedModel(**{k: e[k] for k in ("file", "kind", "preset", "sha256")},
                               object=e.get("object", "")) for e in doc["models"]]
    except FileNotFoundError:
        raise ValueError(f"no {MANIFEST} in {weights_dir}") from None
    except (KeyError, TypeError, json.JSONDecodeError) as err:
        raise ValueError(f"{path} is not a weights manifest ({type(err).__name__}: {err})"
                         ) from None
    for m in models:
        if m.kind not in KINDS or (m.kind == "kiloosf" and not m.object):
            raise ValueError(f"{path}: entry {m.file}: kind must be one of {KINDS} "
                             "(kiloosf with its object)")
    return models


def default_weights_dir() -> Path:
    from osf_common.share import installed_file

    return Path(installed_file("osf_bringup", "weights"))


def _usable(model: ShippedModel, path: Path) -> str | None:
    """None if ``path`` loads as ``model``, else why not."""
    try:
        model.check(path)
        return None
    except (ModelFileError, DynamicsFileError) as err:
        return str(err)


def _shipped_problem(model: ShippedModel, source: Path) -> str | None:
    """None if the shipped ``source`` may be installed, else why not."""
    if not source.is_file():
        return f"shipped model {source} is missing; not used"
    if sha256(source) != model.sha256:
        return f"shipped model {source} does not match its checksum in {MANIFEST}; not used"
    problem = _usable(model, source)
    return None if problem is None else f"shipped model not used: {problem}"


def install_shipped(cache: Path, weights_dir: Path | None = None,
                    wanted: Callable[[ShippedModel], bool] = lambda m: True,
                    log: Callable[[str], object] = print) -> list[Path]:
    """Copies into ``cache`` each wanted shipped model it lacks; returns the paths written.

    A cache file that loads is kept; one that does not (damaged, another file version) is
    moved aside to ``<file>.old`` and replaced, and the log says so."""
    weights_dir = Path(weights_dir) if weights_dir is not None else default_weights_dir()
    if not (weights_dir / MANIFEST).is_file():
        return []
    installed = []
    for model in filter(wanted, read_manifest(weights_dir)):
        dest = model.cache_path(Path(cache))
        if dest.is_file():
            problem = _usable(model, dest)
            if problem is None:
                continue
            log(f"cached model not usable ({problem})")
        source = weights_dir / model.file
        problem = _shipped_problem(model, source)
        if problem is not None:
            log(problem)
            continue
        if dest.is_file():
            os.replace(dest, dest.with_name(dest.name + ".old"))
            log(f"moved the unusable {dest.name} aside to {dest.name}.old")
        with open(source, "rb") as src:
            atomic_write(dest, lambda f, src=src: shutil.copyfileobj(src, f))
        log(f"installed the shipped {model.kind} model {model.file} into {dest.parent}/")
        installed.append(dest)
    return installed
