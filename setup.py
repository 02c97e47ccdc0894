"""ament_python package dmsmd_ros (colcon build; ros2 run dmsmd_ros <executable>)."""

from glob import glob

from setuptools import find_packages, setup
from setuptools.command.develop import develop
from setuptools.command.install_scripts import install_scripts

package_name = "dmsmd_ros"

#: executable -> "module:function" (the console scripts, in lib/dmsmd_ros where ros2 run looks)
EXECUTABLES = {
    "agent": "dmsmd_ros.ros.executables:agent",
    "world": "dmsmd_ros.ros.executables:world",
    "mapper": "dmsmd_ros.ros.executables:mapper",
    "mapping_world": "dmsmd_ros.ros.executables:mapping_world",
    "player": "dmsmd_ros.ros.executables:player",
    "landmark_agent": "dmsmd_ros.ros.executables:landmark_agent",
    "simulate": "dmsmd_ros.ros.executables:simulate",
    "batch": "dmsmd_ros.batch:main",
    "recorder": "dmsmd_ros.ros.executables:recorder",
    "report": "dmsmd_ros.report.__main__:main",
    "bench": "dmsmd_ros.bench.__main__:main",
}

# The scripts setuptools writes for console_scripts look the package up in its installed metadata
# (importlib.metadata) before they import it: in a shell where install/setup.bash is not sourced
# that is a traceback (PackageNotFoundError), and the look-up costs a tenth of a second or more
# before the executable can handle SIGTERM.  These scripts import the function directly and say in
# one line what to source when the package is not on the Python path.
SCRIPT = """# the dmsmd_ros executable {name!r} (written by the package's setup.py)
import sys

try:
    from {module} import {function} as main
except ModuleNotFoundError as exc:
    if (exc.name or "").partition(".")[0] != "dmsmd_ros":
        raise
    sys.stderr.write("error: the dmsmd_ros package is not on this shell's Python path: run "
                     "'source install/setup.bash' in the workspace first (with the venv of the PyPI wheels: "
                     "'source .venv/bin/activate && source install/setup.bash')\\n")
    sys.exit(2)

if __name__ == "__main__":
    sys.exit(main())
"""


def _script(name: str, contents: str | bytes) -> str | bytes:
    """The script of executable ``name`` with the interpreter line setuptools chose; others unchanged."""
    if name not in EXECUTABLES:
        return contents
    text = contents.decode() if isinstance(contents, bytes) else contents
    module, function = EXECUTABLES[name].split(":")
    body = text.splitlines(keepends=True)[0] + SCRIPT.format(name=name, module=module, function=function)
    return body.encode() if isinstance(contents, bytes) else body


class InstallScripts(install_scripts):
    def write_script(self, script_name, contents, mode="t", *ignored):
        super().write_script(script_name, _script(script_name, contents), mode, *ignored)


class Develop(develop):  # colcon build --symlink-install
    def write_script(self, script_name, contents, mode="t", blockers=()):
        super().write_script(script_name, _script(script_name, contents), mode, blockers)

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
    cmdclass={"install_scripts": InstallScripts, "develop": Develop},
)
