"""`hilo train SPEC`: train the spec's learned components and write their artefacts, without running."""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import List, Optional

import typer

from hilo_cli.cli.common import LargeOption, SetOption, with_learned
from hilo_cli.errors import SpecError

NAME = "train"


def command(spec: Path = typer.Argument(..., help="The spec file."),
            out: Optional[Path] = typer.Option(None, "--out", help="Results folder. Default: results/<name>/."),
            set_: Optional[List[str]] = SetOption,
            allow_large: bool = LargeOption,
            retrain: bool = typer.Option(False, "--retrain", help="Train even what is up to date."),
            quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress and no summary lines."),
            plots: bool = typer.Option(True, "--plots/--no-plots", help="Write loss.png and parity.png."),
            onnx: bool = typer.Option(False, "--onnx", help="Also write each network as learning/<name>/model.onnx "
                                                             "(scalers included: raw inputs to raw outputs).")) -> None:
    """Train the learned components of a spec.

    Writes learning/<name>/ (weights.npz, card.json, data.csv when generated, loss.png, parity.png; model.onnx
    with --onnx) and learning/summary.json into results/<name>/ (or --out); the results of an earlier run there
    stay. A component whose data and settings are those of the artefact already there is reused, not trained
    again; `hilo run` into the same folder reuses them too. A network read from an ONNX file is not trained."""
    from hilo_cli.loop.problem import load_problem
    from hilo_cli.output.folder import check_target, publish, staging
    from hilo_cli.output.learning import write_learning

    problem = load_problem(spec, set_ or [], allow_large)
    if not problem.spec.learned:
        raise SpecError("the spec has no learned components to train", problem.smap.locate(()),
                        hint="add a learned: section")
    out_dir = check_target(out if out is not None else Path("results") / problem.spec.name)
    problem = with_learned(problem, out_dir, quiet, retrain)
    tmp = staging(out_dir)
    try:
        _keep_earlier(out_dir, tmp)
        learned = write_learning(tmp, problem, problem.trained, plots)
        if onnx:
            _export_onnx(tmp, problem, learned)
        learned.update({name: {"type": "ann", "onnx": comp.onnx, "trained_because": None}
                        for name, comp in problem.spec.learned.items() if getattr(comp, "onnx", None)})
        summary = {"spec": problem.spec.name, "spec_sha256": problem.sha256, "learned": learned}
        (tmp / "learning").mkdir(exist_ok=True)  # empty when every network is read from ONNX
        (tmp / "learning" / "summary.json").write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
        publish(tmp, out_dir)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    if not quiet:
        typer.echo(f"{problem.spec.name}: {len(learned)} component{'s' if len(learned) != 1 else ''} -> "
                   f"{out_dir / 'learning'}")


def _export_onnx(folder: Path, problem, learned: dict) -> None:
    """learning/<name>/model.onnx of every trained network (learning/onnx_export.py)."""
    from hilo_cli.errors import HiloError
    from hilo_cli.learning.ann import Network

    try:
        import onnx  # noqa: F401

        from hilo_cli.learning.onnx_export import network_onnx
    except ImportError:
        raise HiloError("--onnx needs the onnx package: pip install -e '.[learning]'") from None
    for name, t in problem.trained.items():
        if t.kind != "ann":
            continue
        comp = problem.spec.learned[name]
        net = Network.from_arrays(t.arrays, len(comp.inputs), len(comp.outputs), comp.layers)
        (folder / "learning" / name / "model.onnx").write_bytes(network_onnx(net, name, comp.inputs, comp.outputs))
        learned[name]["onnx_export"] = f"learning/{name}/model.onnx"


def _keep_earlier(out_dir: Path, tmp: Path) -> None:
    """The files of an earlier run in the folder (trajectory.csv, summary.json, plots/) go into the new one:
    training replaces learning/ only."""
    from hilo_cli.output.folder import MARKER

    if not (out_dir / MARKER).is_file():
        return
    for item in out_dir.iterdir():
        if item.name in ("learning", MARKER) or item.is_symlink():
            continue
        if item.is_dir():
            shutil.copytree(item, tmp / item.name, symlinks=True)
        else:
            shutil.copy2(item, tmp / item.name)
