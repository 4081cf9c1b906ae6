"""The package map of docs/architecture.md held against the code: every import of a hilo_cli module (at module
level or inside a function) goes down the layers or stays in its package, module-level imports form no
cycle, modules stay under ~400 lines and functions under ~60 (or say why), and pyproject.toml lists every
package."""

import ast
import re
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PKG = ROOT / "hilo_cli"

# package -> the packages it may import (its own modules always); "core" is hilo_cli/__init__.py and errors.py
LAYERS = ["core", "load", "spec", "lang", "model", "learning", "ocp", "embedded", "control", "estimation", "loop",
          "output", "hil", "suites", "classroom", "cli"]
ALLOWED = {
    "core": set(),
    "load": {"core"},
    "spec": {"core", "load"},
    "lang": {"core", "load"},
    "model": {"core", "load", "spec", "lang"},
    "learning": {"core", "load", "spec", "lang", "model"},
    "ocp": {"core", "load", "spec", "lang", "model"},
    "embedded": {"core", "templates"},
    "control": {"core", "load", "spec", "lang", "model", "learning", "ocp", "embedded"},  # a learned law's network
    # moving horizon estimation solves its window with control's NLP plumbing (options, the compiled step)
    "estimation": {"core", "load", "spec", "lang", "model", "learning", "ocp", "embedded", "control"},
    "loop": {"core", "load", "spec", "lang", "model", "learning", "ocp", "estimation", "control"},
    "output": {"core", "load", "spec", "lang", "model", "learning", "ocp", "estimation", "control", "loop"},
    "hil": {"core", "load", "spec", "lang", "model", "learning", "ocp", "estimation", "embedded", "control", "loop",
            "output"},
    # many runs of specs (suites, goldens, sweeps): the runners and writers below, never the command line
    "suites": {"core", "load", "spec", "lang", "model", "learning", "ocp", "estimation", "embedded", "control", "loop",
               "output"},
    # grading a class (hilo grade): each submission run in a sandboxed process by the runners and writers below
    "classroom": {"core", "load", "spec", "lang", "model", "learning", "ocp", "estimation", "embedded", "control",
                  "loop", "output"},
    "cli": set(LAYERS) - {"cli"},
    "main": {"cli"},
}
MAX_MODULE_LINES = 400
MAX_FUNCTION_LINES = 60


def modules():
    return sorted(p for p in PKG.rglob("*.py") if "__pycache__" not in p.parts)


def package_of(path: Path) -> str:
    rel = path.relative_to(PKG).parts
    if len(rel) == 1:
        return "main" if rel[0] == "__main__.py" else "core"
    return rel[0]


def module_name(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(rel[:-1] if rel[-1] == "__init__" else rel)


def imports(path: Path):
    """(module imported, line, at module level) for every hilo_cli import in the file."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    top = set(id(n) for n in tree.body)
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                raise AssertionError(f"{path}:{node.lineno}: relative import; write hilo_cli.package.module")
            names = [node.module] if node.module else []
        else:
            continue
        out += [(n, node.lineno, id(node) in top) for n in names if n == "hilo_cli" or n.startswith("hilo_cli.")]
    return out


def target_package(module: str) -> str:
    parts = module.split(".")
    if len(parts) == 1 or parts[1] == "errors":
        return "core"
    return parts[1]


def test_every_import_follows_the_layers():
    bad = []
    for path in modules():
        pkg = package_of(path)
        for mod, line, _ in imports(path):
            tgt = target_package(mod)
            if tgt != pkg and tgt not in ALLOWED[pkg]:
                bad.append(f"{path.relative_to(ROOT)}:{line}: {pkg} may not import {mod} ({tgt})")
    assert not bad, "\n".join(bad)


def test_the_check_sees_a_forbidden_import(tmp_path, monkeypatch):
    """The check itself: a model module that imports the loop package is caught."""
    fake = tmp_path / "hilo_cli" / "model" / "bad.py"
    fake.parent.mkdir(parents=True)
    fake.write_text("from hilo_cli.loop.problem import Problem\n")
    monkeypatch.setattr(sys.modules[__name__], "PKG", tmp_path / "hilo_cli")
    pkg = package_of(fake)
    (mod, line, _), = imports(fake)
    assert pkg == "model" and target_package(mod) == "loop" and "loop" not in ALLOWED[pkg]


def test_layers_only_look_down():
    order = {p: i for i, p in enumerate(LAYERS)}
    for pkg, allowed in ALLOWED.items():
        for dep in allowed - {"templates"}:
            assert pkg == "main" or order[dep] < order[pkg], f"{pkg} may import {dep}, which is not below it"


def test_no_import_cycle_at_module_level():
    graph = {module_name(p): {m for m, _, top in imports(p) if top} for p in modules()}
    names = set(graph)

    def resolve(m):  # 'from hilo_cli.x.y import z' names module hilo_cli.x.y (or the package)
        while m not in names and "." in m:
            m = m.rsplit(".", 1)[0]
        return m
    graph = {k: {resolve(m) for m in v} - {k} for k, v in graph.items()}
    state: dict[str, int] = {}

    def visit(n, chain):
        if state.get(n) == 2:
            return
        assert state.get(n) != 1, "import cycle: " + " -> ".join(chain[chain.index(n):] + [n])
        state[n] = 1
        for m in graph.get(n, ()):
            visit(m, chain + [n])
        state[n] = 2

    for n in graph:
        visit(n, [])


@pytest.mark.parametrize("path", modules(), ids=lambda p: str(p.relative_to(PKG)))
def test_module_and_function_sizes(path):
    text = path.read_text(encoding="utf-8")
    assert len(text.splitlines()) <= MAX_MODULE_LINES, f"{path} has {len(text.splitlines())} lines"
    lines = text.splitlines()
    for node in ast.walk(ast.parse(text)):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            n = node.end_lineno - node.lineno + 1
            body = "\n".join(lines[node.lineno - 1:node.end_lineno])
            assert n <= MAX_FUNCTION_LINES or "# long:" in body, \
                f"{path}:{node.lineno}: {node.name} has {n} lines; split it or say why in a '# long:' comment"


def test_pyproject_lists_every_package():
    block = re.search(r"^packages = \[(.*?)\]", (ROOT / "pyproject.toml").read_text(), re.M | re.S).group(1)
    listed = set(re.findall(r'"([a-z_.]+)"', block))
    on_disk = {module_name(p) for p in modules() if p.name == "__init__.py"} | {"hilo_cli.templates"}
    assert listed == on_disk
    assert set(ALLOWED) - {"core", "main"} == {p.split(".")[1] for p in on_disk if p.count(".") == 1} - {"templates"}


def test_architecture_doc_names_every_package():
    doc = (ROOT / "docs" / "architecture.md").read_text()
    for pkg in set(ALLOWED) - {"core", "main"}:
        assert re.search(rf"`{pkg}/`", doc), f"docs/architecture.md does not describe {pkg}/"


def test_a_wheel_carries_the_templates_as_package_data(tmp_path):
    """Built and installed as a plain (not editable) package, hilo finds its templates through
    importlib.resources and renders the solver."""
    import subprocess

    subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation", str(ROOT), "-w",
                    str(tmp_path / "wheel")], check=True, capture_output=True)
    wheel = next((tmp_path / "wheel").glob("hilo-*.whl"))
    subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--target", str(tmp_path / "site"),
                    str(wheel)], check=True, capture_output=True)
    code = ("import sys; sys.path.insert(0, sys.argv[1]); import hilo_cli\n"
            "assert hilo_cli.__file__.startswith(sys.argv[1]), hilo_cli.__file__\n"
            "from hilo_cli.embedded.codegen import environment\n"
            "env = environment()\n"
            "print(*(len(env.loader.get_source(env, t)[0]) for t in ('hilo_mpc_das.c.j2', 'firmware/main.c.j2')))")
    out = subprocess.run([sys.executable, "-c", code, str(tmp_path / "site")], capture_output=True, text=True,
                         cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert all(int(n) > 500 for n in out.stdout.split())
