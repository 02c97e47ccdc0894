"""ament_python package dmsmd_ros (colcon build; ros2 run dmsmd_ros <executable>)."""

from glob import glob

from setuptools import find_packages, setup
from setuptools.command.install_scripts import install_scripts

package_name = "dmsmd_ros"

#: the executables (``ros2 run dmsmd_ros <name>``, ``install/dmsmd_ros/lib/dmsmd_ros/<name>``)
EXECUTABLES = {
    "agent": "dmsmd_ros.ros.executables:agent",
    "world": "dmsmd_ros.ros.executables:world",
    "mapper": "dmsmd_ros.ros.executables:mapper",
    "mapping_world": "dmsmd_ros.ros.executables:mapping_world",
    "simulate": "dmsmd_ros.ros.executables:simulate",
    "batch": "dmsmd_ros.batch:main",
    "recorder": "dmsmd_ros.ros.executables:recorder",
    "report": "dmsmd_ros.report.__main__:main",
    "bench": "dmsmd_ros.bench.__main__:main",
}

#: an executable imports its entry point directly: in a shell without ``source install/setup.bash``
#: it says in one line what to source (setuptools' own wrapper looks the package's metadata up
#: first and fails with a traceback, PackageNotFoundError)
LAUNCHER = '''{header}
"""``ros2 run dmsmd_ros {name}`` (written by the package's setup.py)."""
import sys

try:
    from {module} import {func} as main
except ModuleNotFoundError as e:
    if not (e.name or "").startswith("dmsmd_ros"):
        raise
    print("error: {name}: the dmsmd_ros package is not on this shell's Python path: run "
          "`source install/setup.bash` in the clone (after `source .venv/bin/activate`) first", file=sys.stderr)
    sys.exit(2)
sys.exit(main())
'''


class InstallScripts(install_scripts):
    """setuptools' install_scripts, with :data:`LAUNCHER` as the executables' text."""

    def write_script(self, script_name, contents, mode="t", *ignored):
        if script_name in EXECUTABLES:
            module, func = EXECUTABLES[script_name].split(":")
            contents = LAUNCHER.format(header=contents.splitlines()[0], name=script_name, module=module, func=func)
        super().write_script(script_name, contents, mode, *ignored)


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
    entry_points={"console_scripts": [f"{name} = {target}" for name, target in EXECUTABLES.items()]},
    cmdclass={"install_scripts": InstallScripts},
)
