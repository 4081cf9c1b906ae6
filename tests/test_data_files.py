"""Data files a spec names: one reader for CSV and NPZ, read once when the spec is loaded, located errors."""

import zipfile

import numpy as np
import pytest
from typer.testing import CliRunner

from hilo_cli.cli.app import app
from hilo_cli.errors import SpecError
from hilo_cli.load import data_files
from hilo_cli.loop.closed_loop import run_closed_loop

from helpers import PROBLEMS, problem_from_text

A = np.array([[1.0, 0.1], [0.0, 1.0]])
B = np.array([[0.005], [0.1]])
MODEL = """hilo: 1
name: files
model:
  time: discrete
  dt: 0.1
  states: {{x: {{}}, v: {{}}}}
  inputs: {{a: {{min: -1, max: 1}}}}
  linear:
    A: {A}
    B: {B}
  x0: {{x: 1}}
controller:
  type: lmpc
  Q: [1, 0.1]
simulation: {{steps: 20}}
"""


def spec(A="[[1.0, 0.1], [0.0, 1.0]]", B="[[0.005], [0.1]]"):
    return MODEL.format(A=A, B=B)


def test_matrices_from_csv_and_npz_give_the_loop_of_the_inline_matrices(tmp_path):
    np.savetxt(tmp_path / "A.csv", A, delimiter=",")
    np.savez(tmp_path / "one.npz", B=B)
    np.savez(tmp_path / "two.npz", A=A, B=B)
    inline = run_closed_loop(problem_from_text(spec()))
    for a, b in (("{file: A.csv}", "{file: one.npz}"), ("{file: two.npz, array: A}", "{file: two.npz, array: B}")):
        res = run_closed_loop(problem_from_text(spec(a, b), base_dir=tmp_path))
        np.testing.assert_array_equal(res.X, inline.X)


def test_reference_table_from_npz_gives_the_loop_of_the_csv_table(tmp_path):
    t = np.linspace(0, 10, 501)
    px, py = 30 - 14 * np.cos(t), 30 - 16 * np.sin(t)
    np.savetxt(tmp_path / "ellipse.csv", np.column_stack([t, px, py]), delimiter=",", header="time,px,py",
               comments="")
    np.savez(tmp_path / "ellipse.npz", time=t, px=px, py=py)  # the first array is the abscissa
    text = (PROBLEMS / "bike_trajectory.yaml").read_text().replace("steps: 126", "steps: 10")
    runs = []
    for f in ("ellipse.csv", "ellipse.npz"):
        tab = text.replace('ref: ["30 - 14*cos(t)", "30 - 16*sin(t)"]', f'ref: [{{table: {f}, column: px}}, '
                           f'{{table: {f}, column: py}}]')
        runs.append(run_closed_loop(problem_from_text(tab, base_dir=tmp_path)))
    np.testing.assert_array_equal(runs[0].X, runs[1].X)


def test_every_file_is_read_once_at_load(tmp_path, monkeypatch):
    np.savetxt(tmp_path / "A.csv", A, delimiter=",")
    calls = []
    real = data_files.read_data
    monkeypatch.setattr(data_files, "read_data", lambda full, ref: calls.append(full.name) or real(full, ref))
    p = problem_from_text(spec("{file: A.csv}", "{file: A.csv}".replace("A.csv", "B.csv")).replace(
        "B: {file: B.csv}", "B: [[0.005], [0.1]]"), base_dir=tmp_path)
    run_closed_loop(p)
    assert calls == ["A.csv"]


@pytest.mark.parametrize("content,a,message", [
    ("csv:x,v\n1,0.1\n0,1\n", "{file: A.csv}", "A.csv: a matrix file holds numbers separated by commas, without a "
                                               "header row"),
    ("csv:1,0.1\n0,one\n", "{file: A.csv}", "A.csv: line 2: 'one' is not a number"),
    ("csv:1,0.1\n0\n", "{file: A.csv}", "A.csv: rows must all have the same, non-zero number of columns"),
    ("csv:1,nan\n0,1\n", "{file: A.csv}", "A.csv: it holds NaN or infinite values"),
    ("npz2", "{file: A.npz}", "A.npz: the archive holds 2 arrays (A, B); name one with 'array'"),
    ("npz2", "{file: A.npz, array: C}", "A.npz: no array 'C' in the archive (it holds A, B)"),
    ("npzobj", "{file: A.npz}", "A.npz: member 'A.npy' holds Python objects, not numbers"),
    ("npzbomb", "{file: A.npz}", "A.npz: member 'A.npy' unpacks to 800000128 bytes; at most 10000000 numbers"),
    ("npzshape", "{file: A.npz}", "A.npz: the archive declares more than 10000000 numbers"),
    ("npzjunk", "{file: A.npz}", "A.npz: not a readable NPZ file"),
    ("csv:1,2\n", "{file: ../A.csv}", "'../A.csv' points outside the spec's folder"),
])
def test_bad_data_files_are_located_spec_errors(tmp_path, content, a, message):
    if content.startswith("csv:"):
        (tmp_path / "A.csv").write_text(content[4:])
    elif content == "npz2":
        np.savez(tmp_path / "A.npz", A=A, B=B)
    elif content == "npzbomb":  # 100M zeros: 800 MB unpacked from under 1 MB, refused before it is unpacked
        with zipfile.ZipFile(tmp_path / "A.npz", "w", zipfile.ZIP_DEFLATED) as z, z.open("A.npy", "w",
                                                                                         force_zip64=True) as m:
            np.lib.format.write_array_header_1_0(m, {"descr": "<f8", "fortran_order": False, "shape": (10**8,)})
            for _ in range(100):
                m.write(bytes(8_000_000))
    elif content == "npzshape":  # a header that claims 10^12 numbers over a few bytes of data
        with zipfile.ZipFile(tmp_path / "A.npz", "w") as z, z.open("A.npy", "w") as m:
            np.lib.format.write_array_header_1_0(m, {"descr": "<f8", "fortran_order": False, "shape": (10**12,)})
            m.write(bytes(64))
    elif content == "npzjunk":
        (tmp_path / "A.npz").write_bytes(b"PK\x03\x04" + bytes(100))
    else:
        np.savez(tmp_path / "A.npz", A=np.array([{"a": 1}], dtype=object))  # a pickle: never loaded
    (tmp_path / "sub").mkdir()
    base = tmp_path / "sub" if "../" in a else tmp_path
    with pytest.raises(SpecError) as e:
        problem_from_text(spec(a), base_dir=base)
    assert message in e.value.format()
    assert e.value.format().startswith("test.yaml:9:15: model.linear.A.file: ")  # where the file is named


@pytest.mark.parametrize("case,a,message", [
    ("nul", '{file: "A\\0.csv"}', "is no usable path"),
    ("long", "{file: " + "a" * 5000 + ".csv}", "is no usable path"),
    ("loop", "{file: loop.csv}", "is no usable path"),
    ("cell", "{file: A.csv}", "A.csv: cannot read it: field larger than field limit"),
    ("huge", "{file: A.csv}", "A.csv: the file is 3000000000 bytes; a data file may be at most 50000000"),
])
def test_unusable_paths_and_oversized_files_are_located_errors(tmp_path, case, a, message):
    """Issue 9, class 3: each of these was a traceback of `hilo validate` (a NUL byte, a 5,000-character
    name, a loop of links, a 200k-character CSV cell, a sparse 3 GB file read whole)."""
    if case == "loop":
        (tmp_path / "loop.csv").symlink_to(tmp_path / "loop.csv")
    elif case == "cell":
        (tmp_path / "A.csv").write_text("1," + "1" * 200_000 + "\n0,1\n")
    elif case == "huge":
        with open(tmp_path / "A.csv", "wb") as fh:
            fh.truncate(3_000_000_000)  # sparse: no disk space taken
    (tmp_path / "test.yaml").write_text(spec(a))
    r = CliRunner().invoke(app, ["validate", str(tmp_path / "test.yaml")])
    assert r.exit_code == 2 and (r.exception is None or isinstance(r.exception, SystemExit)), r.output
    assert len(r.output.strip().splitlines()) == 1 and message in r.output, r.output
    assert r.output.startswith(f"error: {tmp_path / 'test.yaml'}:9:15: model.linear.A.file: "), r.output
