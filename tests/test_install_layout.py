"""colcon installed every package where ament and `ros2 run` look for it."""

import os
import runpy
from unittest import mock

import pytest

from ros_harness import INSTALL, REPO

PYTHON_PACKAGES = ["osf_bringup", "osf_common", "osf_perception", "osf_planner", "osf_sim_bridge",
                   "osf_viperx"]


def console_scripts(package: str) -> list[str]:
    """Names of the console scripts a package's setup.py declares, read by running it."""
    source = REPO / "src" / package
    captured = {}
    cwd = os.getcwd()
    os.chdir(source)
    try:
        with mock.patch("setuptools.setup", lambda **kw: captured.update(kw)):
            runpy.run_path(str(source / "setup.py"), run_name="__main__")
    finally:
        os.chdir(cwd)
    entries = captured.get("entry_points", {}).get("console_scripts", [])
    return [entry.split("=")[0].strip() for entry in entries]


@pytest.mark.parametrize("package", PYTHON_PACKAGES + ["osf_interfaces"])
def test_package_is_indexed_with_its_manifest(package):
    assert (INSTALL / package / "share/ament_index/resource_index/packages" / package).is_file()
    manifest = INSTALL / package / "share" / package / "package.xml"
    assert manifest.is_file()
    assert f"<name>{package}</name>" in manifest.read_text()


@pytest.mark.parametrize("package", PYTHON_PACKAGES)
def test_every_console_script_is_an_executable_under_lib(package):
    for name in console_scripts(package):
        exe = INSTALL / package / "lib" / package / name
        assert exe.is_file(), f"{exe} missing"
        assert os.access(exe, os.X_OK), f"{exe} is not executable"


def test_setup_py_reader_sees_declared_scripts(tmp_path):
    """The reader above must find scripts when there are some, or the layout test is blind."""
    pkg = tmp_path / "src" / "demo_pkg"
    pkg.mkdir(parents=True)
    (pkg / "setup.py").write_text(
        "from setuptools import setup\n"
        "setup(name='demo_pkg', entry_points={'console_scripts': "
        "['talker = demo_pkg.talker:main', 'listener=demo_pkg.listener:main']})\n")
    with mock.patch("test_install_layout.REPO", tmp_path):
        assert console_scripts("demo_pkg") == ["talker", "listener"]


def test_interfaces_install_their_python_and_conversions():
    site = INSTALL / "osf_interfaces" / "lib" / "python3.11" / "site-packages" / "osf_interfaces"
    for sub in ("msg", "srv", "action"):
        assert (site / sub / "__init__.py").is_file()
    assert (site / "conversions.py").is_file()
    lib = INSTALL / "osf_interfaces" / "lib"
    assert (lib / "libosf_interfaces__rosidl_typesupport_c.so").is_file()
