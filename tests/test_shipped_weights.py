"""Shipped models: installed into a cache only when the cache lacks a usable one, and only after
their checksum and file-version checks; the repository's own shipped files pass both."""

import json
import shutil
from pathlib import Path

import pytest

from osf_bringup.demo import choose_dynamics
from osf_bringup.weights import MANIFEST, install_shipped, read_manifest, sha256
from osf_common.model_files import write_model_file
from osf_planner.propnet.model import FILE_FORMAT, FILE_VERSION, DynamicsConfig, PropNetDynamics
from osf_planner.propnet.model import model_path as dynamics_path

REPO_WEIGHTS = Path(__file__).resolve().parents[1] / "src" / "osf_bringup" / "weights"


def ship(folder: Path, files: dict[str, Path], checksums: dict[str, str] | None = None) -> Path:
    """A weights folder holding ``files`` (dynamics, preset full) and their manifest."""
    folder.mkdir(parents=True, exist_ok=True)
    models = []
    for name, source in files.items():
        shutil.copyfile(source, folder / name)
        models.append({"file": name, "kind": "dynamics", "preset": "full",
                       "sha256": (checksums or {}).get(name, sha256(folder / name))})
    (folder / MANIFEST).write_text(json.dumps({"models": models}))
    return folder


@pytest.fixture
def dynamics_file(tmp_path):
    path = tmp_path / "made" / "propnet.full.pt"
    path.parent.mkdir()
    PropNetDynamics(DynamicsConfig(hidden=16)).save(path, {"note": "shipped"})
    return path


def test_a_shipped_model_fills_an_empty_cache_once(tmp_path, dynamics_file):
    weights = ship(tmp_path / "weights", {"propnet.full.pt": dynamics_file})
    cache = tmp_path / "cache"
    messages = []
    assert install_shipped(cache, weights, log=messages.append) == [dynamics_path(cache, "full")]
    assert dynamics_path(cache, "full").read_bytes() == dynamics_file.read_bytes()
    assert "installed" in messages[0]
    assert install_shipped(cache, weights, log=messages.append) == []
    # push_demo's choice then uses it without training
    assert choose_dynamics(cache, weights) == dynamics_path(cache, "full")


def test_a_usable_model_of_the_users_is_kept(tmp_path, dynamics_file):
    weights = ship(tmp_path / "weights", {"propnet.full.pt": dynamics_file})
    cache = tmp_path / "cache"
    own = dynamics_path(cache, "full")
    own.parent.mkdir(parents=True)
    PropNetDynamics(DynamicsConfig(hidden=8)).save(own, {"note": "the user's"})
    before = own.read_bytes()
    assert install_shipped(cache, weights, log=lambda m: None) == []
    assert own.read_bytes() == before


def test_an_unusable_cached_model_is_moved_aside_and_replaced(tmp_path, dynamics_file):
    weights = ship(tmp_path / "weights", {"propnet.full.pt": dynamics_file})
    cache = tmp_path / "cache"
    broken = dynamics_path(cache, "full")
    broken.parent.mkdir(parents=True)
    broken.write_bytes(b"half a model")
    messages = []
    assert install_shipped(cache, weights, log=messages.append) == [broken]
    assert broken.read_bytes() == dynamics_file.read_bytes()
    assert broken.with_name(broken.name + ".old").read_bytes() == b"half a model"
    assert any("not usable" in m for m in messages)


def test_a_shipped_file_that_fails_its_checksum_is_not_used(tmp_path, dynamics_file):
    weights = ship(tmp_path / "weights", {"propnet.full.pt": dynamics_file},
                   checksums={"propnet.full.pt": "0" * 64})
    cache = tmp_path / "cache"
    messages = []
    assert install_shipped(cache, weights, log=messages.append) == []
    assert not dynamics_path(cache, "full").exists()
    assert "checksum" in messages[0]


def test_a_shipped_file_of_another_version_is_not_used(tmp_path):
    old = tmp_path / "old.pt"
    write_model_file(old, FILE_FORMAT, FILE_VERSION - 1, {"config": {}, "state": {}})
    weights = ship(tmp_path / "weights", {"propnet.full.pt": old})
    cache = tmp_path / "cache"
    messages = []
    assert install_shipped(cache, weights, log=messages.append) == []
    assert not dynamics_path(cache, "full").exists()
    assert f"version {FILE_VERSION - 1}" in messages[0] and "retrain" in messages[0]


def test_a_bad_manifest_is_named(tmp_path):
    (tmp_path / MANIFEST).write_text(json.dumps({"models": [{"file": "x.pt"}]}))
    with pytest.raises(ValueError, match=MANIFEST):
        read_manifest(tmp_path)
    (tmp_path / MANIFEST).write_text(json.dumps({"models": [
        {"file": "x.pt", "kind": "kiloosf", "preset": "full", "sha256": "0"}]}))
    with pytest.raises(ValueError, match="with its object"):
        read_manifest(tmp_path)


def test_the_repositorys_shipped_models_match_their_manifest_and_load():
    models = read_manifest(REPO_WEIGHTS)
    assert {m.kind for m in models} == {"kiloosf", "dynamics"}
    for model in models:
        path = REPO_WEIGHTS / model.file
        assert sha256(path) == model.sha256, f"{path} differs from {MANIFEST}"
        model.check(path)
