"""Packaging hook: the top-level `models/` folder ships inside the wheel as `payload/models/`.

Everything else is in pyproject.toml. pyproject alone cannot add a package from outside the
`payload/` tree to an automatic package search, so the package list is made here: every
`payload*` package found, plus `payload.models` mapped onto `models/`. Whatever files lie in
`models/` when the wheel is built go in (a retrained model needs no change here);
`payload.paths.models_dir` finds them there, or in `models/` of a source checkout.
"""

from setuptools import find_packages, setup

setup(
    packages=[*find_packages(include=["payload", "payload.*"]), "payload.models"],
    package_dir={"payload.models": "models"},
    package_data={"payload": ["data/*"], "payload.models": ["*"]},
)
