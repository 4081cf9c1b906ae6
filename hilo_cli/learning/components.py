"""Learned components as callables of the equation language, and their training (or reuse).

Before training (hilo validate, and hilo run until its components are ready) a component is a stand-in
with its arity and outputs, so every equation that calls it is checked and built; once trained it is the
CasADi expression of its network or GP. ``train_or_reuse`` trains a component, or reuses the artefact in
a folder when its fingerprint (data + settings) matches; learning/artefacts.py has the rules."""

from __future__ import annotations

import functools
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import casadi as ca
import numpy as np

from hilo_cli.errors import HiloError, ParseError, SpecError, dotted
from hilo_cli.lang.functions import BUILTINS, CONSTANTS, TIME, Function
from hilo_cli.learning import artefacts
from hilo_cli.learning.ann import Network
from hilo_cli.load.source_map import SourceMap

GP_SUFFIXES = ("_std", "_latent_std")


class TrainingError(HiloError):
    """Training did not produce a usable component (a loss that is not finite): exit 1."""


@dataclass
class Trained:
    """A component ready to use: its CasADi functions (mean; for a GP also std and latent std), its
    artefact (arrays and card), and what the results folder shows of it."""

    name: str
    kind: str
    functions: dict[str, ca.Function]
    arrays: dict[str, np.ndarray]
    card: dict
    reused: bool
    why: str = ""  # why it was trained (not trained yet, the data changed, ...)
    parity: tuple[np.ndarray, np.ndarray] | None = None  # true and predicted outputs (validation data)
    generated: dict[str, np.ndarray] | None = None  # the generated training data, for data.csv
    extra: dict = field(default_factory=dict)


def from_onnx(comp) -> bool:
    """Whether the component is a network read from an ONNX file (not trained)."""
    return getattr(comp, "onnx", None) is not None


def trainable(learned: dict) -> dict:
    """The components that are trained (or reused): all but the networks read from ONNX files."""
    return {name: comp for name, comp in learned.items() if not from_onnx(comp)}


def function_names(name: str, comp) -> list[str]:
    return [name] + ([name + s for s in GP_SUFFIXES] if comp.type == "gp" else [])


def check_names(learned: dict, smap: SourceMap) -> None:
    """Component names (and a GP's _std names) may not be built-in functions, constants or time."""
    taken = set(BUILTINS) | set(CONSTANTS) | {TIME, "k"}
    seen: dict[str, str] = {}
    for name, comp in learned.items():
        where = ("learned", name)
        for fname in function_names(name, comp):
            if fname in taken:
                raise SpecError(f"'{fname}' is the name of a built-in function, constant or time", 
                                smap.locate(where, key=True), dotted(where), hint="name the component otherwise")
            if fname in seen:
                raise SpecError(f"'{fname}' is also a name of the component '{seen[fname]}'",
                                smap.locate(where, key=True), dotted(where))
            seen[fname] = name


def check_kernels(name: str, comp, smap: SourceMap) -> dict[str, str]:
    """The kernel expression of each output of a GP, each parsed (errors located in the string)."""
    from hilo_cli.learning.kernels import parse_kernel

    path = ("learned", name, "kernel")
    if isinstance(comp.kernel, str):
        texts = {o: comp.kernel for o in comp.outputs}
        places = {o: path for o in comp.outputs}
    else:
        extra = set(comp.kernel) - set(comp.outputs)
        missing = [o for o in comp.outputs if o not in comp.kernel]
        if extra or missing:
            where = path + (sorted(extra)[0],) if extra else path
            raise SpecError(f"a kernel per output names each output once: {', '.join(comp.outputs)}",
                            smap.locate(where, key=bool(extra)), dotted(where))
        texts, places = dict(comp.kernel), {o: path + (o,) for o in comp.outputs}
    for o, text in texts.items():
        try:
            parse_kernel(text)
        except ParseError as e:
            raise SpecError(e.message, smap.locate(places[o], e.offset, text), dotted(places[o]), hint=e.hint) from None
    return texts


def _caller(fn: ca.Function, n_out: int) -> Callable:
    def build(*args):
        out = fn(ca.vertcat(*args))
        return out if n_out > 1 else out[0]
    return build


def _stand_in(name: str, n_out: int, used: set | None) -> Callable:
    def build(*args):
        if used is not None:
            used.add(name)
        # a smooth, nonlinear function of every argument, in their type (SX or MX): the structure checks of a
        # spec (what depends on which variable, is it linear) see what the trained component will have
        value = ca.tanh(sum(args[1:], args[0]))
        return ca.vertcat(*[value] * n_out) if n_out > 1 else value
    return build


def table_entries(learned: dict, trained: dict[str, Trained] | None = None, used: set | None = None,
                  files=None, smap: SourceMap | None = None) -> list[Function]:
    """The callables of the components: trained ones, networks read from ONNX files (``files`` holds their
    bytes; errors located by ``smap``), or stand-ins of the right shape (which add the component's name to
    ``used`` when an equation calls them)."""
    out = []
    for name, comp in learned.items():
        n_in, n_out = len(comp.inputs), len(comp.outputs)
        outputs = tuple(comp.outputs) if n_out > 1 else ()
        for fname in function_names(name, comp):
            t = (trained or {}).get(name)
            if from_onnx(comp) and files is not None:
                build = _caller(onnx_network(name, comp, files, smap), n_out)
            elif t is not None:
                build = _caller(t.functions[fname], n_out)
            else:
                build = _stand_in(name, n_out, used)
            out.append(Function(fname, n_in, n_in, build, outputs))
    return out


def onnx_network(name: str, comp, files, smap: SourceMap) -> ca.Function:
    """The network of the component's ONNX file (read by the loader), rebuilt in CasADi; a SpecError at the
    file's name when hilo does not rebuild it."""
    from hilo_cli.learning.onnx_tensors import OnnxError

    where = ("learned", name, "onnx")
    try:
        return _onnx_cached(files.binary(where), name, len(comp.inputs), len(comp.outputs))
    except OnnxError as e:
        raise SpecError(f"{comp.onnx}: {e.message}", smap.locate(where), dotted(where), hint=e.hint) from None


@functools.lru_cache(maxsize=4)
def _onnx_cached(data: bytes, name: str, n_in: int, n_out: int) -> ca.Function:
    """One rebuild per file and shape: a problem is built again once its other components are trained."""
    from hilo_cli.learning.onnx_import import onnx_function

    return onnx_function(data, name, n_in, n_out)


def ann_functions(name: str, net: Network) -> dict[str, ca.Function]:
    return {name: net.function(name)}


def gp_functions(name: str, outputs) -> dict[str, ca.Function]:
    from hilo_cli.learning.gp import casadi_gp

    x = ca.SX.sym("x", outputs[0].X.shape[1])
    mean, std, latent = casadi_gp(outputs, x)
    return {name: ca.Function(name, [x], [mean]), name + "_std": ca.Function(name + "_std", [x], [std]),
            name + "_latent_std": ca.Function(name + "_latent_std", [x], [latent])}


def settings(comp) -> dict:
    """What decides a component's training, for its fingerprint: the spec section (JSON-normalised)."""
    return json.loads(comp.model_dump_json())


def rebuild(name: str, comp, arrays: dict[str, np.ndarray]) -> dict[str, ca.Function]:
    """The functions of an artefact's arrays; ValueError when they do not fit the spec's component."""
    if comp.type == "ann":
        return ann_functions(name, Network.from_arrays(arrays, len(comp.inputs), len(comp.outputs), comp.layers))
    from hilo_cli.learning.gp import from_arrays

    outputs = from_arrays(arrays)
    if len(outputs) != len(comp.outputs) or any(o.X.shape[1] != len(comp.inputs) for o in outputs):
        raise ValueError("the GP has other inputs or outputs than the spec's")
    return gp_functions(name, outputs)


def reuse(name: str, comp, folder: Path | None, fp: str) -> tuple[Trained | None, str]:
    """The component from the artefact in ``folder`` when it is the one of fingerprint ``fp``."""
    if folder is None:
        return None, "not trained yet"
    arrays, card, why = artefacts.read(folder, fp)
    if arrays is None:
        return None, why
    try:
        functions = rebuild(name, comp, arrays)
    except (ValueError, KeyError, RuntimeError) as e:
        return None, f"weights.npz does not fit the component ({str(e)[:120]})"
    return Trained(name, comp.type, functions, arrays, card, reused=True), ""
