"""Package setup for bricard_hand_kinematics (ament_python; also installable with pip)."""

from setuptools import find_packages, setup

PACKAGE = "bricard_hand_kinematics"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
    ],
    install_requires=["setuptools", "numpy"],
    zip_safe=True,
    maintainer="Bricard hand maintainers",
    maintainer_email="maintainers@bricard-hand.org",
    description="Bricard palm kinematics, palm transmission, kinematics node and analysis.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "palm_analysis = bricard_hand_kinematics.analysis:main",
            "kinematics_node = bricard_hand_kinematics.kinematics_node:main",
        ],
    },
)
