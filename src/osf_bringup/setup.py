from glob import glob

from setuptools import find_packages, setup

package_name = "osf_bringup"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/graphs", glob("graphs/*.yaml")),
        ("share/" + package_name + "/weights", glob("weights/*")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="osf-push developers",
    maintainer_email="dev@osf-push.org",
    description="How the osf-push graph starts: the graph runner and graph files, push_demo, "
                "closed-loop trials in the simulator.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "push_demo = osf_bringup.nodes.push_demo:main",
            "run_graph = osf_bringup.launcher:main",
        ],
    },
)
