from glob import glob

from setuptools import find_packages, setup

package_name = "osf_planner"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config", glob("config/*.yaml")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="osf-push developers",
    maintainer_email="dev@osf-push.org",
    description="PropNet-style GNN dynamics, its training, and MPPI over pusher velocities.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "train_dynamics = osf_planner.propnet.training:main",
            "planner = osf_planner.nodes.planner:main",
        ],
    },
)
