"""The package's one build step beyond setuptools' defaults: the MAVLink dialect module.

``bridge/dialect/crp_v20.py`` is generated from ``bridge/dialect/crp.xml`` with pymavlink's mavgen
when the package is built: into the wheel, or into the source tree for an editable install
(setuptools' convention for generated files in editable mode). A companion computer then never
writes a cache at run time. Everything else about the package is in pyproject.toml.
"""

import sys
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

ROOT = Path(__file__).resolve().parent


class BuildPyWithDialect(build_py):
    def run(self) -> None:
        super().run()
        sys.path.insert(0, str(ROOT))
        try:
            from bridge import dialect
        finally:
            sys.path.remove(str(ROOT))
        if self.editable_mode:
            target = dialect.BUILT
        else:
            target = Path(self.build_lib) / "bridge" / "dialect" / dialect.BUILT.name
        if not (target.exists() and dialect.built_is_current(target)):
            target.parent.mkdir(parents=True, exist_ok=True)
            dialect.build(target)


setup(cmdclass={"build_py": BuildPyWithDialect})
