"""docs/security.md states the limits and the refused solver options that are in force: it changes with them."""

from pathlib import Path

import pytest

from hilo_cli.control import generated, lmpc, nmpc
from hilo_cli.lang import parser
from hilo_cli.load import data_files, yaml_reader
from hilo_cli.loop import limits
from hilo_cli.spec import base
from hilo_cli.spec.solver_options import REFUSED

DOC = (Path(__file__).parent.parent / "docs" / "security.md").read_text()
ROWS = {line.split("|")[1].strip(): line for line in DOC.splitlines() if line.startswith("| ") and "---" not in line}


def row(start: str) -> str:
    found = [line for key, line in ROWS.items() if key.startswith(start)]
    assert len(found) == 1, f"docs/security.md has no single row starting with {start!r}"
    return found[0]


@pytest.mark.parametrize("start,value", [
    ("spec file", f"{yaml_reader.MAX_FILE_BYTES // 1_000_000} MB"),
    ("YAML values", f"{yaml_reader.MAX_NODES:,}"),
    ("YAML nesting", f"{yaml_reader.MAX_DEPTH} levels"),
    ("one equation string", f"{parser.MAX_LENGTH:,}"),
    ("brackets, signs", f"| {parser.MAX_NESTING} |"),
    ("operators on one path", f"| {parser.MAX_DEPTH} |"),
    ("`eye(n)`", f"{base.MAX_MATRIX_SIDE:,} a side"),
    ("data file", f"{data_files.MAX_FILE_BYTES // 1_000_000} MB"),
    ("numbers in one data file", f"{data_files.MAX_NUMBERS:,}"),
    ("rows of a data file", f"{data_files.MAX_ROWS:,}"),
    ("* NMPC variables", f"{nmpc.MAX_NLP_VARIABLES:,}"),
    ("* linear MPC QP variables, dense", f"{lmpc.MAX_QP_VARIABLES['daqp']:,}"),
    ("* linear MPC QP variables, sparse", f"{lmpc.MAX_QP_VARIABLES['osqp']:,}"),
    ("* generated solver", f"{generated.MAX_CODEGEN_INPUTS:,} inputs over the horizon, "
                           f"{generated.MAX_CODEGEN_ROWS:,} rows"),
    ("* numbers in `trajectory.csv`", f"{limits.MAX_TRAJECTORY_VALUES:,}"),
])
def test_limits_in_the_doc_are_the_limits_in_force(start, value):
    assert value in row(start)


def test_every_refused_option_is_named_in_the_doc():
    missing = [k for k in REFUSED if f"`{k}`" not in DOC]
    assert not missing, missing


def test_the_two_qp_rows_cover_every_solver():
    dense, sparse = ("daqp", "qpoases", "qrqp"), ("osqp", "hpipm")
    assert set(lmpc.MAX_QP_VARIABLES) == set(dense + sparse)
    assert len({lmpc.MAX_QP_VARIABLES[s] for s in dense}) == len({lmpc.MAX_QP_VARIABLES[s] for s in sparse}) == 1
    assert all(s in row("* linear MPC QP variables, dense") for s in dense)
    assert all(s in row("* linear MPC QP variables, sparse") for s in sparse)
