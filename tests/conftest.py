import os
import sys
import tempfile
from pathlib import Path

import pytest

# Tests talk only over this machine, and ROS logs go to a throw-away folder.
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("ROS_LOG_DIR", tempfile.mkdtemp(prefix="osf-ros-log-"))
sys.path.insert(0, str(Path(__file__).parent))

from ros_harness import private_context  # noqa: E402


@pytest.fixture
def ros_context():
    """(context, domain_id): a private rclpy Context on a unique domain id, always shut down."""
    with private_context() as pair:
        yield pair


@pytest.fixture(scope="session")
def briefly_trained_models(tmp_path_factory):
    """``get(name) -> (model, report)``: KiloOSF models trained here, once per session and
    object, in a throw-away cache (``get.cache``, ``get.preset``), for the tests of training:
    the quick preset's data with half its iterations, which still clears the training test's
    PSNR bound in half the time. The bits of a trained model differ from one CPU to the next
    (the float kernels do), so a test of what the estimator does with a model takes the
    shipped ones (``shipped_models``)."""
    from dataclasses import replace

    from osf_perception.kiloosf.training import PRESETS, train_object

    cache = tmp_path_factory.mktemp("kiloosf-cache")
    preset = replace(PRESETS["quick"], name="brief", iterations=PRESETS["quick"].iterations // 2)
    trained = {}

    def get(name):
        if name not in trained:
            trained[name] = train_object(name, preset, cache, progress=False)
        return trained[name]

    get.cache, get.preset = cache, preset.name
    return get


@pytest.fixture(scope="session")
def trained_dynamics(tmp_path_factory):
    """(model, report, cache, preset): PropNet dynamics trained here once per session, for the
    test of training: the quick preset's data with a third of its epochs, which still beats not
    moving on held-out rollouts (a third of its data did not). Tests of what the planner does
    with a model take the shipped one (``shipped_dynamics``)."""
    from dataclasses import replace

    from osf_planner.propnet.training import PRESETS, train_dynamics

    preset = replace(PRESETS["quick"], name="tiny", epochs=10)
    cache = tmp_path_factory.mktemp("dynamics-cache")
    model, report = train_dynamics(preset, cache, seed=0, progress=False)
    return model, report, cache, preset


def install_shipped_into(cache: Path, kind: str) -> list[Path]:
    """The project's shipped models of ``kind`` (src/osf_bringup/weights, as installed) copied
    into ``cache`` the way a first ``make demo`` does; fails naming why one was not usable."""
    from osf_bringup.weights import default_weights_dir, install_shipped, read_manifest

    log = []
    paths = install_shipped(cache, wanted=lambda m: m.kind == kind, log=log.append)
    shipped = [m for m in read_manifest(default_weights_dir()) if m.kind == kind]
    assert shipped and len(paths) == len(shipped), (
        f"the shipped {kind} models must load with this code; retrain and re-ship them "
        f"(tools/ship_weights.py): {log}")
    return paths


@pytest.fixture(scope="session")
def shipped_models(tmp_path_factory):
    """``get(name) -> model``: the shipped quick-preset KiloOSF models, installed into a
    throw-away cache (``get.cache``, ``get.preset``). The same bits on every machine, so that
    what the estimator does with them is the same figure wherever the suite runs."""
    from osf_perception.kiloosf.model import KiloOSF, model_path

    cache = tmp_path_factory.mktemp("shipped-kiloosf-cache")
    install_shipped_into(cache, "kiloosf")
    loaded = {}

    def get(name):
        if name not in loaded:
            loaded[name] = KiloOSF.load(model_path(cache, name, get.preset), name)
        return loaded[name]

    get.cache, get.preset = cache, "quick"
    return get


@pytest.fixture(scope="session")
def shipped_dynamics(tmp_path_factory):
    """(model, path): the shipped PropNet dynamics (``train_dynamics --preset full``), the
    model a first ``make demo`` plans with; fixed bits, like ``shipped_models``."""
    from osf_planner.propnet.model import PropNetDynamics

    (path,) = install_shipped_into(tmp_path_factory.mktemp("shipped-dynamics-cache"), "dynamics")
    return PropNetDynamics.load(path), path
