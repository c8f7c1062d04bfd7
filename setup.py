"""Packages are derived, never listed: every package below bake/ (a new product, layout or stage
is one folder), plus the top-level kernels/ folder installed as bake.kernels, so it never collides
with the unrelated PyPI package called `kernels`. Everything else is in pyproject.toml."""

from setuptools import find_packages, setup

setup(packages=[*find_packages(include=["bake", "bake.*"]), "bake.kernels"],
      package_dir={"bake": "bake", "bake.kernels": "kernels"})
