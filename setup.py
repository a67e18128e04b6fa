"""Package layout beyond pyproject.toml: the repository keeps the Hydra configs in ``conf/`` at
its root, and the wheel carries them inside the package as ``nser/conf`` (package data), so an
installed nser finds them wherever it lives (``nser.app.job.find_conf_dir``)."""

from setuptools import find_namespace_packages, find_packages, setup

CONF_PACKAGES = ["nser.conf", *(f"nser.conf.{p}" for p in find_namespace_packages(where="conf"))]

setup(
    packages=[*find_packages(include=["nser", "nser.*"]), *CONF_PACKAGES],
    package_dir={"nser.conf": "conf"},
    package_data={p: ["*"] for p in CONF_PACKAGES},  # every config file (yaml, and any other)
)
