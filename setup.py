from glob import glob

from setuptools import find_packages, setup

package_name = "contact_planner"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(include=[package_name, package_name + ".*", "hexapod_driver", "hexapod_driver.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config", glob("config/*.yaml")),
        ("share/" + package_name + "/config/gaits", glob("config/gaits/*.json")),
        ("share/" + package_name + "/launch", glob("launch/*.py")),
    ],
    package_data={"hexapod_driver": ["fastdds_profiles.xml"]},
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="contact_planner maintainers",
    maintainer_email="maintainers@contact-planner.dev",
    description="Contact planning for multi-legged robots by spin-model duality.",
    license="Apache-2.0",
    extras_require={"test": ["pytest"]},
    tests_require=["pytest"],
    entry_points={
        "console_scripts": [
            "contact-planner = contact_planner.cli:main",
            "driver_node = hexapod_driver.driver_node:main",
            "planner_node = contact_planner.ros.planner_node:main",
            "evaluation_node = contact_planner.ros.evaluation_node:main",
            "sim_robot_node = contact_planner.ros.sim_robot_node:main",
            "executor_node = contact_planner.ros.executor_node:main",
        ],
    },
)
