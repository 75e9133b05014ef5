"""Map the top-level folders engine/, nodes/, server/ onto the import names fabflow.*.

DESIGN.md keeps the three parts side by side at the top of the repository; importing them as
``fabflow.engine`` etc. avoids claiming the generic names ``engine`` or ``server`` in
site-packages. Everything else lives in pyproject.toml.
"""

from setuptools import find_packages, setup

ROOTS = ("engine", "nodes", "server")
packages = ["fabflow"]
for root in ROOTS:
    packages.append(f"fabflow.{root}")
    packages += [f"fabflow.{root}.{sub}" for sub in find_packages(root)]

setup(
    packages=packages,
    package_dir={"fabflow": "fabflow", **{f"fabflow.{r}": r for r in ROOTS}},
    include_package_data=True,
)
