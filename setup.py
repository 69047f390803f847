"""Which packages the wheel holds; everything else is in pyproject.toml.

config/ stays at the repository's top level (machine configs, the URDF, the example daemon
config) and is installed as the package ``c5xd.bundled``, which c5xd/machine/bundled.py reads with
importlib.resources; config/klipper/ (the Klipper machine's printer.cfg) as c5xd.bundled.klipper. pyproject.toml alone cannot add a mapped package to the ones it finds.
"""
from setuptools import find_packages, setup

setup(
    packages=find_packages(include=["c5xd*", "kinematics*", "slicing*", "clients*"]) + ["c5xd.bundled", "c5xd.bundled.klipper"],
    package_dir={"c5xd.bundled": "config"},
)
