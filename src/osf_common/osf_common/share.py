"""Files a package installs under share/<package>/, where its nodes find them by default."""

from __future__ import annotations

from pathlib import Path


def installed_file(package: str, relative: str) -> str:
    """share/<package>/<relative> of the installed workspace (e.g. a calibration file)."""
    from ament_index_python.packages import get_package_share_directory

    return str(Path(get_package_share_directory(package)) / relative)
