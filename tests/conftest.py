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
def quick_models(tmp_path_factory):
    """``get(name) -> (model, report)``: quick-preset KiloOSF models trained here, once per
    session and object, in a throw-away cache (``get.cache``)."""
    from osf_perception.kiloosf.training import PRESETS, train_object

    cache = tmp_path_factory.mktemp("kiloosf-cache")
    trained = {}

    def get(name):
        if name not in trained:
            trained[name] = train_object(name, PRESETS["quick"], cache, progress=False)
        return trained[name]

    get.cache = cache
    return get


@pytest.fixture(scope="session")
def quick_dynamics(tmp_path_factory):
    """(model, report, cache): the quick-preset PropNet dynamics, trained once per session."""
    from osf_planner.propnet.training import PRESETS, train_dynamics

    cache = tmp_path_factory.mktemp("dynamics-cache")
    model, report = train_dynamics(PRESETS["quick"], cache, seed=0, progress=False)
    return model, report, cache
