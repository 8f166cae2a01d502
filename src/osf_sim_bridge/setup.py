from glob import glob

from setuptools import find_packages, setup

package_name = "osf_sim_bridge"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config", glob("config/*.yaml")),
        # The simulated rig is one of the project's calibration files; install it where the
        # nodes look.
        ("share/" + package_name + "/calib", ["../../calib/sim_default.yaml",
                                               "../../calib/charuco_board.png"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="osf-push developers",
    maintainer_email="dev@osf-push.org",
    description="PyBullet world, training-data generation and the pybullet_bridge node.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "pybullet_bridge = osf_sim_bridge.nodes.pybullet_bridge:main",
            "generate_push_data = osf_sim_bridge.datagen:push_data_main",
            "generate_object_views = osf_sim_bridge.datagen:object_views_main",
        ],
    },
)
