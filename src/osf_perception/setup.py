from glob import glob

from setuptools import find_packages, setup

package_name = "osf_perception"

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
    description="KiloOSF scattering functions, light and pose estimation, cameras, calibration.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "train_kiloosf = osf_perception.kiloosf.training:main",
            "camera_ingest = osf_perception.nodes.camera_ingest:main",
            "estimator = osf_perception.nodes.estimator:main",
            "calibrator = osf_perception.nodes.calibrator:main",
            "calibrate_cameras = osf_perception.calibration.calibrate:main",
        ],
    },
)
