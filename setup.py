"""ament_python package dmsmd_ros (colcon build; ros2 run dmsmd_ros <executable>)."""

from glob import glob

from setuptools import find_packages, setup

package_name = "dmsmd_ros"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/msg_schemas", sorted(glob("msg_schemas/*"))),
        ("share/" + package_name + "/scenarios", sorted(glob("scenarios/*.yaml"))),
        ("share/" + package_name + "/fastdds", sorted(glob("dmsmd_ros/ros/fastdds/*.xml"))),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="dmsmd_ros maintainers",
    maintainer_email="maintainers@users.noreply.dmsmdros.example",
    description="Distributed Bayesian estimation on marginal densities (DMSMD) for ROS 2",
    license="MIT",
    tests_require=["pytest"],
    entry_points={
        "console_scripts": [
            "agent = dmsmd_ros.ros.executables:agent",
            "world = dmsmd_ros.ros.executables:world",
            "mapper = dmsmd_ros.ros.executables:mapper",
            "mapping_world = dmsmd_ros.ros.executables:mapping_world",
            "player = dmsmd_ros.ros.executables:player",
            "simulate = dmsmd_ros.ros.executables:simulate",
            "batch = dmsmd_ros.batch:main",
            "recorder = dmsmd_ros.ros.executables:recorder",
            "report = dmsmd_ros.report.__main__:main",
            "bench = dmsmd_ros.bench.__main__:main",
        ],
    },
)
