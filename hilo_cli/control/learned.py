"""The learned controller: u = law(states, t), a learned component (trained on its teacher's samples,
loop/teacher.py), projected onto the input bounds. Its stage cost and constraints are its teacher's, so a
closed loop of the law is scored as the teacher's would be."""

from __future__ import annotations

import time

import casadi as ca
import numpy as np

from hilo_cli.control.base import ControllerKind, Problem, SolveInfo, kind_of
from hilo_cli.errors import SpecError, rebase


def _law(problem: Problem):
    """The component, the indices of its inputs in (states, t), checked."""
    c, smap, m = problem.spec.controller, problem.smap, problem.model
    where = ("controller", "law")
    comp = problem.spec.learned.get(c.law)
    if comp is None:
        raise SpecError(f"'{c.law}' is not a learned component", smap.locate(where), "controller.law",
                        hint=f"learned: {', '.join(problem.spec.learned) or 'none'}")
    known = list(m.states) + ["t"]
    bad = [n for n in comp.inputs if n not in known]
    if bad:
        raise SpecError(f"the law's input '{bad[0]}' is not a state of the model or t", smap.locate(where),
                        "controller.law", hint=f"a law's inputs are among: {', '.join(known)}")
    if list(comp.outputs) != list(m.inputs):
        raise SpecError(f"the law's outputs ({', '.join(comp.outputs)}) must be the model's inputs "
                        f"({', '.join(m.inputs)}), in order", smap.locate(where), "controller.law")
    return comp, [known.index(n) for n in comp.inputs]


def teacher_path(problem: Problem) -> str:
    """Where the law's inline teacher sits in the spec (a teacher file's errors keep their own paths)."""
    comp = problem.spec.learned.get(problem.spec.controller.law)
    inline = comp is not None and comp.teacher is not None and comp.teacher.controller is not None
    return f"learned.{problem.spec.controller.law}.teacher.controller" if inline else "controller"


class LearnedLaw(ControllerKind):
    def __init__(self, fn: ca.Function, index: list[int], lb: np.ndarray, ub: np.ndarray, project: bool):
        self.fn, self.index, self.lb, self.ub, self.project = fn, index, lb, ub, project

    @classmethod
    def check(cls, problem: Problem) -> None:
        """The law, and its teacher as a run would set it up (nothing trained)."""
        _law(problem)
        tp = cls._teacher(problem)
        if problem.spec.controller.compare and tp is None:
            raise SpecError("compare: true needs a law trained on a teacher (learned.<law>.teacher)",
                            problem.smap.locate(("controller", "compare")), "controller.compare",
                            hint="the law has no teacher to compare with; remove compare")
        if tp is not None and not (tp.model_uses_learned and not tp.trained):
            try:
                kind_of(tp.spec.controller).check(tp)
            except SpecError as e:
                raise rebase(e, "controller", teacher_path(problem)) from None

    @classmethod
    def from_problem(cls, problem: Problem) -> "LearnedLaw":
        comp, index = _law(problem)
        c = problem.spec.controller
        lb, ub = problem.model.bounds["u"]
        from hilo_cli.learning.components import from_onnx, onnx_network

        if from_onnx(comp):  # a law trained elsewhere, read from its ONNX file
            return cls(onnx_network(c.law, comp, problem.files, problem.smap), index, lb, ub, c.project)
        got = problem.trained.get(c.law)
        if got is None:
            raise SpecError(f"the law '{c.law}' is not trained yet", problem.smap.locate(("controller", "law")),
                            "controller.law", hint="hilo run and hilo train train it")
        return cls(got.functions[c.law], index, lb, ub, c.project)

    def solve(self, x, t: float = 0.0, z0=None):
        start = time.perf_counter()
        args = np.concatenate([np.asarray(x, dtype=float).ravel(), [t]])[self.index]
        u = np.asarray(self.fn(args)).ravel()
        if self.project:
            u = np.clip(u, self.lb, self.ub)
        ok = bool(np.all(np.isfinite(u)))
        return u, SolveInfo(ok, "learned" if ok else "not finite", 0, time.perf_counter() - start, float("nan"))

    @classmethod
    def _teacher(cls, problem: Problem):
        return problem.teachers.get(problem.spec.controller.law)

    @classmethod
    def stage_costs(cls, problem: Problem, res) -> np.ndarray:
        """The teacher's stage cost (zeros when the law has no teacher)."""
        tp = cls._teacher(problem)
        return np.zeros(res.steps) if tp is None else kind_of(tp.spec.controller).stage_costs(tp, res)

    @classmethod
    def constraint_violation(cls, problem: Problem, res) -> float:
        tp = cls._teacher(problem)
        return 0.0 if tp is None else kind_of(tp.spec.controller).constraint_violation(tp, res)
