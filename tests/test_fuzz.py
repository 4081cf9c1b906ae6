"""Hostile and mutated specs through `hilo validate`, as a stranger's spec would come: exit code 0, 1 or 2 only,
never a traceback or an internal error, and every line of an exit-2 message names file:line:column.

The variants are the shipped problems mutated by a seeded mutator (lines deleted, doubled, swapped, values
replaced by hostile ones: huge or odd numbers, control characters, deep brackets, YAML tags and aliases, shell
syntax, file names, solver options that name files, ...), so the run is the same every time."""

import random
import re
from pathlib import Path

import pytest
from typer.testing import CliRunner

from hilo_cli.cli.app import app

from helpers import PROBLEMS

VARIANTS = 2000
HOSTILE = [
    "1e308", "-1e308", "1e-320", "0", "-0", "nan", ".inf", "-.inf", "9" * 5000, "0x7fffffffffffffff", "''", "~",
    "[]", "{}", "[[1, 2], [3]]", "'eye(100000000)'", "'zeros(5, 0)'", "'diag()'", "{file: ../../etc/passwd}",
    "{file: /etc/passwd}", "{file: 'a\\0b'}", "{table: x.csv, column: y}", "!!python/object/apply:os.system [ls]",
    "&a [*a]", "*nowhere", "'$(shell touch X)'", "'x*/'", "\"\\f\"", "'" + "(" * 300 + "x" + ")" * 300 + "'",
    "'" + "+".join(["x"] * 400) + "'", "'sin(x, x, x)'", "'x^^2'", "'1/0'", "'sqrt(-1)'", "'t'", "dt",
    "{output_file: /tmp/hilo-fuzz-out}", "{hsllib: x.so}", "{dump: true}", "{max_iter: -5}", "true", "no",
    "'\\u202e'", "10000000", "-3", "1.5", "'ref_x'", "{type: nmpc}", "{type: lqr}", "{type: lmpc, horizon: 0}",
    "{daqp: {eps_prox: 1}}", "{tol: [1, 2]}", "{name: daqp, options: {osqp.eps_abs: 1}}", "{x: {min: 1, max: 0}}",
]
KEYS = ["horizon", "steps", "dt", "min", "max", "weight", "ref", "expr", "integrator", "solver", "options", "name",
        "type", "x0", "equations", "Q", "R", "P", "x_ref", "u_ref", "method", "degree", "substeps", "tol", "path"]


def mutate(text: str, rng: random.Random) -> str:
    lines = text.splitlines()
    for _ in range(rng.randint(1, 3)):
        if not lines:
            break
        i = rng.randrange(len(lines))
        kind = rng.random()
        if kind < 0.15:
            del lines[i]
        elif kind < 0.25:
            lines.insert(i, lines[i])
        elif kind < 0.35:
            j = rng.randrange(len(lines))
            lines[i], lines[j] = lines[j], lines[i]
        elif kind < 0.75 and ":" in lines[i]:  # a value replaced by a hostile one
            head = lines[i].split(":", 1)[0]
            lines[i] = f"{head}: {rng.choice(HOSTILE)}"
        elif kind < 0.85:  # a key of the spec given a hostile value under the same mapping
            indent = len(lines[i]) - len(lines[i].lstrip())
            lines.insert(i, " " * indent + f"{rng.choice(KEYS)}: {rng.choice(HOSTILE)}")
        elif kind < 0.92:  # characters inside a line
            pos = rng.randrange(len(lines[i]) + 1)
            lines[i] = lines[i][:pos] + rng.choice(["(", ")", "*", "^", "'", '"', "{", "}", "[", "]", ",", "\t",
                                                    "\x00", "\x0c", "#", "&x ", "*x", "\\"]) + lines[i][pos:]
        else:
            lines = lines[:i]  # cut short
    return "\n".join(lines) + "\n"


def variants():
    rng = random.Random(2026)
    sources = sorted(PROBLEMS.glob("*.yaml"))
    texts = [p.read_text() for p in sources]
    for n in range(VARIANTS):
        k = rng.randrange(len(texts))
        yield n, sources[k].name, mutate(texts[k], rng)


LOCATED = re.compile(r"^error: .+?:\d+:\d+: ")


def problems_with(r) -> str | None:
    """What is wrong with one `hilo validate` result, or None."""
    if r.exit_code not in (0, 1, 2):
        return f"exit code {r.exit_code}"
    if r.exception is not None and not isinstance(r.exception, SystemExit):
        return f"escaped: {r.exception!r}"
    if "Traceback" in r.output or "internal error" in r.output:
        return "traceback"
    if r.exit_code == 2:
        for line in r.output.strip().splitlines():
            if not LOCATED.match(line):
                return f"unlocated line {line!r}"
    return None


@pytest.mark.parametrize("chunk", range(4))
def test_mutated_specs_get_exit_0_1_or_2_and_located_messages(tmp_path, chunk):
    runner = CliRunner()
    counts = {0: 0, 1: 0, 2: 0}
    bad = []
    for n, source, text in variants():
        if n % 4 != chunk:
            continue
        path = tmp_path / f"v{n}.yaml"
        path.write_text(text, encoding="utf-8")
        r = runner.invoke(app, ["validate", str(path)])
        wrong = problems_with(r)
        if wrong:
            bad.append(f"variant {n} of {source}: {wrong}\n{text}\n--- output:\n{r.output}")
        else:
            counts[r.exit_code] += 1
    assert not bad, f"{len(bad)} bad results; the first:\n" + "\n\n".join(bad[:3])
    assert counts[2] > 0.5 * sum(counts.values())  # most mutants are wrong, and said to be
    assert not list(Path("/tmp").glob("hilo-fuzz-out*"))  # no option made a solver write a file
