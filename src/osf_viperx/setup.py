from glob import glob

from setuptools import find_packages, setup

package_name = "osf_viperx"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config", glob("config/*.yaml")),
        # The arm's mount on the table is one of the project's calibration files.
        ("share/" + package_name + "/calib", ["../../calib/vx300s_mount.yaml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="osf-push developers",
    maintainer_email="dev@osf-push.org",
    description="ViperX 300 6DOF pusher: kinematics, IK, joint paths and the viperx_driver node.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "viperx_driver = osf_viperx.nodes.viperx_driver:main",
        ],
    },
)
