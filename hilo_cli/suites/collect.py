"""What a suite runs: the specs of folders (every *.yaml / *.json in it that is not a suite file), of glob
patterns, or of suite files (suite.yaml: specs with overrides and tolerances), each an Item with its golden
folder beside the spec and a work folder of its own."""

from __future__ import annotations

import glob as globbing
from pathlib import Path

from hilo_cli.errors import SpecError
from hilo_cli.spec.suite import Tolerances
from hilo_cli.suites.runner import Item

SPEC_SUFFIXES = (".yaml", ".yml", ".json")


def is_suite_file(path: Path) -> bool:
    return path.stem.startswith("suite") and path.suffix in SPEC_SUFFIXES


def _suite(path: Path, work: Path) -> tuple[list[Item], Tolerances]:
    from hilo_cli.load.yaml_reader import load_bytes
    from hilo_cli.spec.suite import parse_suite

    data, smap, _ = load_bytes(path)
    suite = parse_suite(data, smap)
    items = []
    for k, e in enumerate(suite.specs):
        spec = (path.parent / e.spec).resolve()
        if not spec.is_file():
            raise SpecError(f"spec file '{e.spec}' not found", smap.locate(("specs", k, "spec")), f"specs[{k}].spec")
        name = e.name or spec.stem
        golden = spec.parent / (f"{name}.golden" if e.name else f"{spec.name}.golden")
        items.append(Item(name, spec, list(e.set), golden, work / name, e.tolerance))
    return items, suite.tolerance


def _plain(spec: Path, work: Path) -> Item:
    return Item(spec.stem, spec, [], spec.parent / f"{spec.name}.golden", work / spec.stem)


def collect(targets: list[str], work: Path) -> tuple[list[Item], Tolerances]:
    """The items of the targets, in order, and the default tolerances (a suite file's, else atol 1e-8, rtol
    1e-6). A name twice is an error (two entries would share a work folder)."""
    items: list[Item] = []
    tol = Tolerances()
    for t in targets:
        p = Path(t)
        if p.is_dir():
            found = sorted(f for f in p.iterdir() if f.is_file() and f.suffix in SPEC_SUFFIXES and not is_suite_file(f))
            items += [_plain(f.resolve(), work) for f in found]
        elif p.is_file() and is_suite_file(p):
            more, tol = _suite(p.resolve(), work)
            items += more
        elif p.is_file():
            items.append(_plain(p.resolve(), work))
        else:
            matches = sorted(Path(m) for m in globbing.glob(t))
            if not matches:
                raise SpecError(f"'{t}' is no file, folder or pattern that matches a file",
                                hint="give spec files, folders of specs, suite.yaml files or glob patterns")
            items += [_plain(m.resolve(), work) for m in matches if m.is_file() and not is_suite_file(m)]
    names = [i.name for i in items]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise SpecError(f"two specs named '{twice[0]}' in one suite", hint="list them in a suite.yaml with names")
    return items, tol
