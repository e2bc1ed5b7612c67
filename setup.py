"""Lists the packages under each folder of pyproject's `[tool.setuptools.package-dir]` map, so a dataset or
method dropped in as a package (`datasets/<name>/`, `methods/<name>/`) installs with no edit here."""

import tomllib
from pathlib import Path

from setuptools import find_packages, setup

package_dir = tomllib.loads(Path(__file__).with_name("pyproject.toml").read_text())["tool"]["setuptools"]["package-dir"]
packages = [name for name in package_dir]
for name, folder in package_dir.items():
    packages += [f"{name}.{sub}" for sub in find_packages(folder) if f"{name}.{sub.split('.')[0]}" not in package_dir]
setup(packages=sorted(set(packages)))
