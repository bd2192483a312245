"""ament_python build of graph_motion_glow_ros."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "graph_motion_glow_ros"
TOOLS = [
    "completer",
    "completer_managed",
    "train",
    "prepare_data",
    "evaluate",
    "replay",
    "record",
    "complete_bag",
    "bench",
]

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    package_data={PACKAGE: ["models/*.pt", "models/*.md", "samples/*.npz", "samples/*.md"]},
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/launch", glob("launch/*.launch.py")),
        (f"share/{PACKAGE}/config", glob("config/*.yaml")),
        (f"share/{PACKAGE}/config/skeletons", glob("config/skeletons/*.yaml")),
        (f"share/{PACKAGE}/config/models", glob("config/models/*.yaml")),
        (f"share/{PACKAGE}/config/markers", glob("config/markers/*.yaml")),
    ],
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="graph_motion_glow_ros maintainers",
    maintainer_email="maintainers@graph-motion-glow-ros.invalid",
    description=(
        "Live motion-capture completion with graph-based normalizing flows (STMG, SMG, MG)."
    ),
    license="BSD-3-Clause",
    extras_require={"test": ["pytest", "hypothesis"]},
    entry_points={"console_scripts": [f"{tool} = {PACKAGE}.{tool}:main" for tool in TOOLS]},
)
