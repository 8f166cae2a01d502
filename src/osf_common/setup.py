from setuptools import find_packages, setup

package_name = "osf_common"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config", ["config/fastdds.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="osf-push developers",
    maintainer_email="dev@osf-push.org",
    description="Pieces every osf-push package uses: the cache folder, atomic writes, dataset "
                "shards, model files, installed share files and the node runner.",
    license="Apache-2.0",
)
