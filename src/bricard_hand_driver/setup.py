"""Package setup for bricard_hand_driver (ament_python; also installable with pip)."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "bricard_hand_driver"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/launch", glob("launch/*.launch.py")),
        # config/ links to the repository's config/: parameter files and udev rules.
        (f"share/{PACKAGE}/config", glob("config/*.yaml") + glob("config/*.rviz")),
        (f"share/{PACKAGE}/config/udev", glob("config/udev/*.rules")),
    ],
    install_requires=["setuptools", "numpy", "pyserial"],
    zip_safe=True,
    maintainer="Bricard hand maintainers",
    maintainer_email="maintainers@bricard-hand.org",
    description="Feetech servo bus, fingertip pressure link, grasp controller, hardware simulator.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "hardware_sim = bricard_hand_driver.sim.hardware_sim:main",
            "driver_node = bricard_hand_driver.driver_node:main",
            "grasp_node = bricard_hand_driver.grasp_node:main",
            "hand_node = bricard_hand_driver.hand_node:main",
            "demo = bricard_hand_driver.demo:main",
            "plot_recording = bricard_hand_driver.recording:main",
            "calibrate_fsr = bricard_hand_driver.sensor.calibrate:main",
            "hand_description = bricard_hand_driver.description_tool:main",
            "hand_setup = bricard_hand_driver.hand_setup:main",
        ],
    },
)
