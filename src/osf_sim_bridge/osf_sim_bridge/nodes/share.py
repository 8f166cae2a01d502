"""Files this package installs, where its nodes find them by default."""

from pathlib import Path


def installed_calibration(name: str) -> str:
    """A calibration file of ``calib/`` as installed under share/osf_sim_bridge/calib."""
    from ament_index_python.packages import get_package_share_directory

    return str(Path(get_package_share_directory("osf_sim_bridge")) / "calib" / name)
