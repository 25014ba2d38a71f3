"""ament_python package pcatmd_control.

Node executables are wrapper scripts installed as data files under lib/pcatmd_control, because pip
ignores setup.cfg's install_scripts and ros2run looks in <prefix>/lib/<package>/ (REFERENCE §5).
They are deliberately *not* console_scripts, so a colcon build does not install a second,
different file under the same name.
"""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "pcatmd_control"
NODE_EXECUTABLES = ["filter_node", "phase_controller_node", "velocity_predictor_node", "atmd_node_set"]

data_files = [
    ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
    (f"share/{PACKAGE}", ["package.xml"]),
    # The specimen configs (config/ is a link to the repo's config/): a node started with no
    # --params-file finds config/paper_specimen.yaml here through the ament index.
    (f"share/{PACKAGE}/config", sorted(glob("config/*.yaml"))),
]
if NODE_EXECUTABLES:
    data_files.append((f"lib/{PACKAGE}", [f"scripts/{exe}" for exe in NODE_EXECUTABLES]))

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test", "tests"]),
    package_data={"pcatmd_control": ["data/buildings/*/*.json"], "pcatmd_control.nodes": ["*.xml"]},
    include_package_data=True,
    data_files=data_files,
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="pcatmd developers",
    maintainer_email="pcatmd@example.org",
    description="PCA-ATMD for ROS 2 Jazzy: pcatmd_control",
    license="Apache-2.0",
    entry_points={"console_scripts": []},
)
