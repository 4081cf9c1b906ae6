"""Learned components in specs, from the command line: used anywhere an expression is (equations, outputs,
costs, constraints, references), their artefacts reused or retrained by hash, and bad input as one located
line with exit 2."""

import hashlib
import json
import re

import numpy as np
import pytest
from typer.testing import CliRunner

from hilo_cli.cli.app import app

pytest.importorskip("torch")
pytest.importorskip("sklearn")

SPEC = """hilo: 1
name: s
model:
  dt: 0.1
  states: {x: {}}
  inputs: {u: {min: -1, max: 1}}
  equations: |
    dx/dt = -f(x) + u
  outputs:
    yo: {expr: "f(x)"}
learned:
  f:
    type: ann
    inputs: [x]
    outputs: [y]
    layers: [8]
    epochs: 40
    data: {file: d.csv}
controller:
  type: nmpc
  horizon: 5
  stage_cost:
    - {vars: [x], ref: ["f(0.5)"], weight: [1]}
    - {vars: [u], weight: [0.01]}
  constraints:
    - "f(x) <= 0.3"
simulation:
  steps: 8
"""


def write_data(folder, n=200, nan=False, shift=0.0):
    x = np.linspace(-2, 2, n)
    y = np.sin(x) + shift
    if nan:
        y[17] = np.nan
    rows = ["t,x,u,y"] + [f"{0.1 * k!r},{float(a)!r},{float(np.cos(a))!r},{float(b)!r}"
                          for k, (a, b) in enumerate(zip(x, y))]
    (folder / "d.csv").write_text("\n".join(rows) + "\n")


def cli(*args):
    return CliRunner().invoke(app, [str(a) for a in args])


@pytest.fixture
def spec(tmp_path):
    write_data(tmp_path)
    (tmp_path / "s.yaml").write_text(SPEC)
    return tmp_path / "s.yaml"


def test_a_network_in_equations_outputs_costs_constraints_and_references(spec, tmp_path):
    """The trained network, rebuilt from weights.npz by numpy, is what the run used: in the output column, in the
    reference (f(0.5)) and in the constraint f(x) <= 0.3 that the closed loop keeps."""
    from hilo_cli.learning.ann import Network

    r = cli("run", spec, "--out", tmp_path / "o", "--no-plots")
    assert r.exit_code == 0, r.output
    lines = (tmp_path / "o" / "trajectory.csv").read_text().splitlines()
    head, rows = lines[0].split(","), np.array([[float(v) if v else np.nan for v in ln.split(",")] for ln in lines[1:]])
    col = {h: rows[:, i] for i, h in enumerate(head)}
    with np.load(tmp_path / "o" / "learning" / "f" / "weights.npz", allow_pickle=False) as z:
        net = Network.from_arrays(dict(z), 1, 1, [8])
    assert np.allclose(col["yo"], net.numpy(col["x"][:, None])[:, 0], atol=1e-12)
    assert np.allclose(col["ref_x"][:-1], net.numpy(np.array([[0.5]]))[0, 0], atol=1e-12)
    assert np.all(col["yo"] <= 0.3 + 1e-6) and col["yo"].max() > 0.25  # the constraint is active, and kept
    card = json.loads((tmp_path / "o" / "learning" / "f" / "card.json").read_text())
    assert card["weights_sha256"] == hashlib.sha256((tmp_path / "o" / "learning" / "f" /
                                                     "weights.npz").read_bytes()).hexdigest()
    assert {"torch", "numpy", "hilo"} <= set(card["versions"]) and len(card["losses"]["train"]) == 40
    assert (tmp_path / "o" / "summary.json").is_file()


def _train(spec, out, *more):
    r = cli("train", spec, "--out", out, "--no-plots", *more)
    assert r.exit_code == 0, r.output
    card = json.loads((out / "learning" / "f" / "card.json").read_text())
    return r.output, card, (out / "learning" / "f" / "weights.npz").read_bytes()


def test_an_artefact_is_reused_until_its_data_or_settings_change(spec, tmp_path):
    out = tmp_path / "o"
    text, card, weights = _train(spec, out)
    assert "f: training (not trained yet)" in text
    text, card2, weights2 = _train(spec, out)
    assert "f: reused" in text and card2 == card and weights2 == weights
    # the same seed trains bit-equal weights: --retrain gives the same file
    text, card3, weights3 = _train(spec, out, "--retrain")
    assert "f: training (--retrain)" in text and weights3 == weights
    # another setting: a new fingerprint and new weights
    text, card4, weights4 = _train(spec, out, "--set", "learned.f.seed=5")
    assert "f: training (the data or the settings changed)" in text
    assert card4["fingerprint"] != card["fingerprint"] and weights4 != weights
    # the data file changed (one value in it): trained again, and back to the first data gives the first weights
    write_data(spec.parent, shift=1e-9)
    text, card5, _ = _train(spec, out)
    assert "f: training (the data or the settings changed)" in text and card5["fingerprint"] != card["fingerprint"]
    write_data(spec.parent)
    text, card6, weights6 = _train(spec, out)
    assert "f: training" in text and card6["fingerprint"] == card["fingerprint"] and weights6 == weights
    # hilo run into the same folder reuses what hilo train wrote
    r = cli("run", spec, "--out", out, "--no-plots")
    assert r.exit_code == 0 and "f: reused" in r.output


@pytest.mark.parametrize("damage", ["garbage", "other weights", "card"])
def test_a_corrupted_artefact_is_retrained_never_loaded(spec, tmp_path, damage):
    out = tmp_path / "o"
    _, card, weights = _train(spec, out)
    folder = out / "learning" / "f"
    if damage == "garbage":
        (folder / "weights.npz").write_bytes(b"PK\x03\x04" + b"\x00" * 100)
        why = "weights.npz is not the file its card names"
    elif damage == "other weights":  # a valid NPZ, but not the one the card names
        with np.load(folder / "weights.npz") as z:
            arrays = {k: z[k] for k in z.files}
        arrays["W0"] = arrays["W0"] * 2
        np.savez(folder / "weights.npz", **arrays)
        why = "weights.npz is not the file its card names"
    else:
        (folder / "card.json").write_text("{not json")
        why = "the artefact cannot be read"
    text, card2, weights2 = _train(spec, out)
    assert f"f: training ({why}" in text
    assert weights2 == weights and card2["fingerprint"] == card["fingerprint"]


BAD = [  # (text to replace, its replacement) in SPEC, and what the one line says
    (("file: d.csv", "file: nope.csv"), "learned.f.data.file: data file 'nope.csv' not found"),
    (("inputs: [x]", "inputs: [xx]"), "learned.f.inputs[0]: no column 'xx'"),
    ("NAN", "learned.f.data.file: "),
    (("-f(x) + u", "-f(x, u) + u"), "model.equations: 'f' takes 1 argument, got 2"),
    (("layers: [8]", "layers: []"), "learned.f.layers: expected at least 1 item, got none"),
    (("layers: [8]", "layers: [4000, 4000]"), "learned.f: the network has 16,016,001 weights and biases"),
    (('yo: {expr: "f(x)"}', 'yo: {expr: "f(x)[3]"}'), "'f' has 1 output; there is no output 3"),
    (("file: d.csv", "file: ../d.csv"), "points outside the spec's folder"),
    (("epochs: 40", "epochs: 40\n    activation: [tanh, relu]"), "2 activations for 1 hidden layers"),
    ("GP:rbf +", "learned.f.kernel: "),
    ("GP:rbf(length=2)", "unknown option 'length' of 'rbf'"),
]


def _edit(text: str, how) -> str:
    if isinstance(how, str) and how.startswith("GP:"):
        return text.replace("    type: ann\n", f"    type: gp\n    kernel: \"{how[3:]}\"\n").replace(
            "    layers: [8]\n    epochs: 40\n", "")
    old, new = how
    assert old in text
    return text.replace(old, new.replace("\\n", "\n"), 1)


@pytest.mark.parametrize("how, message", BAD, ids=[m for _, m in BAD])
def test_bad_input_is_one_located_line_exit_2(tmp_path, how, message):
    write_data(tmp_path, nan=how == "NAN")
    text = SPEC if how == "NAN" else _edit(SPEC, how)
    (tmp_path / "s.yaml").write_text(text)
    for command in ("validate", "train", "run"):
        r = cli(command, tmp_path / "s.yaml", *([] if command == "validate" else ["--out", tmp_path / "o"]))
        lines = r.output.strip().splitlines()
        assert r.exit_code == 2, (command, r.output)
        assert len(lines) == 1 and "Traceback" not in r.output, r.output
        assert re.match(r"error: .*s\.yaml:\d+:\d+: ", lines[0]) and message in lines[0], lines[0]
        if how == "NAN":
            assert "not a finite number" in lines[0] or "NaN" in lines[0] or "nan" in lines[0], lines[0]
    assert not (tmp_path / "o").exists()  # nothing written


def test_the_plant_file_must_be_a_spec_beside_this_one(spec, tmp_path):
    text = SPEC.replace("simulation:\n", "simulation:\n  plant: {file: %s}\n")
    for target, message in [("truth.yaml", "not found"), ("../truth.yaml", "outside the spec's folder")]:
        (tmp_path / "s.yaml").write_text(text % target)
        r = cli("validate", tmp_path / "s.yaml")
        assert r.exit_code == 2 and len(r.output.strip().splitlines()) == 1, r.output
        assert re.match(r"error: .*s\.yaml:\d+:\d+: simulation\.plant", r.output) and message in r.output, r.output
    # a plant whose states differ from the controller's model
    (tmp_path / "truth.yaml").write_text(SPEC.replace("states: {x: {}}", "states: {x: {}, w: {}}").replace(
        "dx/dt = -f(x) + u", "dx/dt = -sin(x) + u\n    dw/dt = x").replace('"f(x)"}', '"sin(x)"}'))
    (tmp_path / "s.yaml").write_text(text % "truth.yaml")
    r = cli("validate", tmp_path / "s.yaml")
    assert r.exit_code == 2 and "simulation.plant" in r.output and "state" in r.output, r.output


def test_a_gp_on_repeated_inputs_without_noise_is_a_run_failure_with_a_hint(tmp_path):
    """Each input three times and noise 0: the kernel matrix is singular; exit 1 with what to do (it was exit 3,
    an internal error)."""
    x = np.repeat(np.linspace(-1, 1, 20), 3)
    (tmp_path / "d.csv").write_text("t,x,u,y\n" + "".join(f"{0.1 * i!r},{a!r},0.0,{float(np.sin(a))!r}\n"
                                                         for i, a in enumerate(x.tolist())))
    text = SPEC.replace("    type: ann\n", "    type: gp\n    kernel: rbf\n    noise: 0\n").replace(
        "    layers: [8]\n    epochs: 40\n", "")
    (tmp_path / "s.yaml").write_text(text)
    r = cli("train", tmp_path / "s.yaml", "--out", tmp_path / "o")
    assert r.exit_code == 1 and "Traceback" not in r.output, r.output
    assert "error: fitting 'f' failed: output 0: the kernel matrix of 'rbf' is not positive definite" in r.output
    assert "add a white kernel term" in r.output and not (tmp_path / "o").exists()
    (tmp_path / "s.yaml").write_text(text.replace("noise: 0", "noise: 1.0e-6"))
    assert cli("train", tmp_path / "s.yaml", "--out", tmp_path / "o").exit_code == 0


def test_linearize_uses_the_trained_network_not_its_stand_in(spec, tmp_path, monkeypatch):
    """hilo linearize (and codegen, hil) printed the Jacobian of the validate stand-in tanh(x): it trains (or
    reuses results/<name>/) first. The same seed trains the same network, so A = -f'(0.5) of hilo train's."""
    from hilo_cli.learning.ann import Network

    monkeypatch.chdir(tmp_path)
    _, _, _ = _train(spec, tmp_path / "o")
    with np.load(tmp_path / "o" / "learning" / "f" / "weights.npz", allow_pickle=False) as z:
        net = Network.from_arrays(dict(z), 1, 1, [8])
    h = 1e-6
    slope = (net.numpy(np.array([[0.5 + h]])) - net.numpy(np.array([[0.5 - h]])))[0, 0] / (2 * h)
    r = CliRunner().invoke(app, ["linearize", str(spec), "--at", "x=0.5", "--at", "u=0"])
    assert r.exit_code == 0, r.output
    A = json.loads(r.stdout)["A"][0][0]
    assert abs(A + slope) < 1e-6 and abs(A + (1 - np.tanh(0.5) ** 2)) > 1e-3


def test_train_into_a_run_folder_keeps_the_run(spec, tmp_path):
    assert cli("run", spec, "--out", tmp_path / "o", "--no-plots").exit_code == 0
    run_csv = (tmp_path / "o" / "trajectory.csv").read_bytes()
    run_summary = (tmp_path / "o" / "summary.json").read_bytes()
    r = cli("train", spec, "--out", tmp_path / "o", "--no-plots", "--retrain")
    assert r.exit_code == 0, r.output
    assert (tmp_path / "o" / "trajectory.csv").read_bytes() == run_csv
    assert (tmp_path / "o" / "summary.json").read_bytes() == run_summary
    assert json.loads((tmp_path / "o" / "learning" / "summary.json").read_text())["learned"]


def test_a_seed_beyond_what_the_trainers_take_is_refused_at_its_key(spec, tmp_path):
    for seed in (2 ** 64, 4294967296):
        (tmp_path / "s.yaml").write_text(SPEC.replace("epochs: 40", f"epochs: 40\n    seed: {seed}"))
        r = cli("validate", tmp_path / "s.yaml")
        assert r.exit_code == 2 and len(r.output.strip().splitlines()) == 1, r.output
        assert re.match(r"error: .*s\.yaml:\d+:\d+: learned\.f\.seed: input should be less than or equal", r.output)


def test_generated_data_uses_the_plants_parameters_and_needs_two_rows(tmp_path):
    text = SPEC.replace("dx/dt = -f(x) + u", "dx/dt = -a*x + u").replace(
        "  states: {x: {}}", "  states: {x: {}}\n  parameters: {a: {value: 1}}").replace(
        "    data: {file: d.csv}\n", "    generate: {steps: 50, excitation: {inputs: {u: [-1, 1]}}}\n").replace(
        "inputs: [x]", "inputs: [x, u]").replace("outputs: [y]", "outputs: [dx_dt]").replace(
        'yo: {expr: "f(x)"}', 'yo: {expr: "x"}').replace('ref: ["f(0.5)"]', "ref: [0.5]").replace(
        '"f(x) <= 0.3"', '"x <= 0.3"').replace("simulation:\n", "simulation:\n  parameters: {a: 5}\n")
    (tmp_path / "s.yaml").write_text(text)
    r = cli("train", tmp_path / "s.yaml", "--out", tmp_path / "o", "--no-plots")
    assert r.exit_code == 0, r.output
    lines = (tmp_path / "o" / "learning" / "f" / "data.csv").read_text().splitlines()
    head = lines[0].split(",")
    rows = np.array([[float(v) for v in ln.split(",")] for ln in lines[1:]])
    col = {h: rows[:, i] for i, h in enumerate(head)}
    assert np.allclose(col["dx_dt"], -5 * col["x"] + col["u"], atol=1e-12)  # a = 5, the plant's
    (tmp_path / "s.yaml").write_text(text.replace("steps: 50,", "steps: 2, every: 5,"))
    r = cli("validate", tmp_path / "s.yaml")
    assert r.exit_code == 2 and "learned.f.generate.every: 2 steps, every 5th kept, leave 1 row" in r.output


def test_non_finite_training_is_a_run_failure_and_writes_nothing(tmp_path):
    write_data(tmp_path)
    text = (tmp_path / "d.csv").read_text().splitlines()
    big = [text[0]] + [",".join(c if i != 3 else repr(float(c) * 1e305) for i, c in enumerate(ln.split(",")))
                       for ln in text[1:]]
    (tmp_path / "d.csv").write_text("\n".join(big) + "\n")
    (tmp_path / "s.yaml").write_text(SPEC.replace("    type: ann\n", "    type: gp\n    kernel: rbf\n").replace(
        "    layers: [8]\n    epochs: 40\n", ""))
    r = cli("train", tmp_path / "s.yaml", "--out", tmp_path / "o", "--no-plots")
    assert r.exit_code == 1 and "cannot be used" in r.output and "Traceback" not in r.output, r.output
    assert not (tmp_path / "o").exists()


def test_an_artefact_that_unpacks_to_gigabytes_is_not_unpacked(spec, tmp_path):
    import hashlib
    import zipfile

    out = tmp_path / "o"
    _train(spec, out)
    folder = out / "learning" / "f"
    with np.load(folder / "weights.npz") as z:
        arrays = {k: z[k] for k in z.files}
    arrays["W0"] = np.zeros((8, 5_000_000))  # 320 MB of zeros, a few hundred kB compressed
    with zipfile.ZipFile(folder / "weights.npz", "w", zipfile.ZIP_DEFLATED) as zf:
        for k, a in arrays.items():
            with zf.open(k + ".npy", "w") as f:
                np.lib.format.write_array(f, a, allow_pickle=False)
    card = json.loads((folder / "card.json").read_text())
    card["weights_sha256"] = hashlib.sha256((folder / "weights.npz").read_bytes()).hexdigest()
    (folder / "card.json").write_text(json.dumps(card))
    text, _, _ = _train(spec, out)
    assert "f: training (weights.npz cannot be read" in text and "declares more than" in text


def test_a_data_file_naming_a_column_twice_is_refused(tmp_path):
    """The last of two columns 'x' was silently the one trained on."""
    (tmp_path / "d.csv").write_text("# a comment line\nt,x,x,y\n0,1,2,3\n0.1,1,2,3\n0.2,1,2,3\n")
    (tmp_path / "s.yaml").write_text(SPEC)
    r = cli("validate", tmp_path / "s.yaml")
    assert r.exit_code == 2 and len(r.output.strip().splitlines()) == 1, r.output
    assert "learned.f.data.file: d.csv: line 2: the header names the column 'x' twice" in r.output
