"""Packaging beyond pyproject.toml: the robot files, shipped weights and topologies go into the wheel.

``robots/`` (robot TOMLs and ``weights/``) and ``topology/`` are installed as the package data
``convoy/_shipped/robots`` and ``convoy/_shipped/topology`` by mapping those packages onto the
repository's folders (nothing is copied in git); ``convoy.files.shipped`` finds them in a wheel and
in a checkout. ``find_packages`` lives here because pyproject's ``packages.find`` cannot add mapped
packages.
"""

from setuptools import find_packages, setup

SHIPPED = {
    "convoy._shipped.robots": "robots",
    "convoy._shipped.robots.weights": "robots/weights",
    "convoy._shipped.topology": "topology",
}

setup(packages=find_packages(include=["convoy", "convoy.*"]) + list(SHIPPED), package_dir=SHIPPED)
