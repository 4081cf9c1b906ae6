"""The pytest plugin (entry point pytest11): every `*.hilo.yaml` file (and the files that the `specs` globs of a
`[tool.hilo]` table in the rootdir's pyproject.toml name) is a test item that runs the spec and holds it
against its golden results (<spec>.golden/, written by `hilo suite update`), so a lab's plain `pytest` run
covers its specs."""

from __future__ import annotations

import fnmatch
from pathlib import Path

import pytest

SUFFIX = ".hilo.yaml"


def _globs(config) -> list[str]:
    pyproject = Path(str(config.rootpath)) / "pyproject.toml"
    if not pyproject.is_file():
        return []
    import tomllib

    try:
        table = tomllib.loads(pyproject.read_text(encoding="utf-8")).get("tool", {}).get("hilo", {})
    except (tomllib.TOMLDecodeError, OSError):
        return []
    specs = table.get("specs", [])
    if not isinstance(specs, list) or not all(isinstance(g, str) for g in specs):
        raise pytest.UsageError(f"{pyproject}: [tool.hilo] specs is a list of glob patterns, e.g. "
                                "specs = [\"specs/*.yaml\"]")
    return [g for g in specs if g]


def pytest_collect_file(file_path: Path, parent):
    rel = file_path.relative_to(Path(str(parent.config.rootpath))).as_posix() \
        if file_path.is_relative_to(Path(str(parent.config.rootpath))) else file_path.name
    if ".golden/" in rel or file_path.parent.name.endswith(".golden"):  # a golden's own files are not specs
        return None
    if file_path.name.endswith(SUFFIX) or any(fnmatch.fnmatch(rel, g) for g in _globs(parent.config)):
        return HiloSpecFile.from_parent(parent, path=file_path)
    return None


class HiloSpecFile(pytest.File):
    def collect(self):
        yield HiloSpecItem.from_parent(self, name=self.path.name)


class HiloFailure(Exception):
    pass


class HiloSpecItem(pytest.Item):
    def runtest(self):
        import tempfile

        from hilo_cli.spec.suite import Tolerances
        from hilo_cli.suites.collect import _plain
        from hilo_cli.suites.golden import Tolerance, compare, deterministic
        from hilo_cli.suites.runner import run_item

        with tempfile.TemporaryDirectory() as tmp:
            item = _plain(self.path, Path(tmp))
            item.work = Path(tmp) / "run"
            out = run_item(item)
        if out.kind != "ran":
            raise HiloFailure(f"{out.kind.replace('_', ' ')}: {out.message}")
        tol = Tolerances()
        v = compare(out.table, deterministic(out.summary), item.golden, None, Tolerance(tol.atol or 1e-8,
                                                                                        tol.rtol or 1e-6))
        if not v.ok:
            raise HiloFailure(v.message)

    def repr_failure(self, excinfo):
        if isinstance(excinfo.value, HiloFailure):
            return f"{self.path.name}: {excinfo.value}"
        return super().repr_failure(excinfo)

    def reportinfo(self):
        return self.path, 0, f"hilo spec {self.path.name}"
