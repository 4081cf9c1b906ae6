"""Why a solve of an NMPC failed: its NLP solved once more as a feasibility problem, in which every state
bound, path, terminal and rate constraint and the largest slack of a soft constraint may be relaxed at a cost
(the sum of the relaxations, in the variables' units), while the model's equations, x_0 = the measured state,
the inputs' bounds and the intervals stay hard. The rows the cheapest relaxation needs are the likely cause,
named by their spec text; none needed means the problem was feasible and the solver failed for another reason
(its status says which). A measured state outside its own bounds is named too: the plant (or the estimate)
left the range the controller's model keeps it in. This runs once a run, after its first failed step."""

from __future__ import annotations

import casadi as ca
import numpy as np

STRUCTURAL = {"gap", "coll", "init", "alg"}  # the model's equations and x_0: never relaxed
EDGE = 1e-7  # relaxations below EDGE (relative to the bound) are the feasibility solve's own round-off
HARD_VARIABLES = {"u", "dt", "v"}  # actuator limits and the intervals stay as they are; v: collocation values
BLOCKS = {  # constraint row kinds of the transcription -> (objective block, spec list, rows of the block used)
    "path0": ("path", "constraints", lambda c: c.uses_input),
    "path": ("path", "constraints", lambda c: np.ones(c.n, dtype=bool)),
    "pathN": ("path", "constraints", lambda c: ~c.uses_input),
    "final": ("final", "terminal_constraints", lambda c: np.ones(c.n, dtype=bool)),
    "rate": ("rate", "rate_bounds", lambda c: np.ones(c.n, dtype=bool)),
}


def _block(problem, which: str):
    obj = problem.objective
    if which == "rate":
        return obj.rates.bounds if getattr(obj, "rates", None) is not None else None
    return getattr(obj, which)


def _lookup(problem, base: str):
    """(spec section, constraint block, the block's rows of that kind) of a transcription kind, or None."""
    if base not in BLOCKS:
        return None
    which, section, mask_of = BLOCKS[base]
    c = _block(problem, which)
    return None if c is None else (section, c, mask_of(c))


def _constraint_row(problem, kind: str, j: int) -> tuple[str, str] | None:
    """(what, spec path) of row j of a constraint block as the transcription added it (hard rows; the soft
    ones with their '_lo'/'_hi' rows)."""
    soft_side = kind.endswith(("_lo", "_hi"))
    found = _lookup(problem, kind[:-3] if soft_side else kind)
    if found is None:
        return None
    section, c, mask = found
    if not soft_side:
        rows = np.flatnonzero(mask & ~c.soft)
    else:
        soft = np.flatnonzero(mask & c.soft)
        bound = c.lb if kind.endswith("_lo") else c.ub
        rows = soft[np.isfinite(bound[soft])]
    if j >= len(rows):
        return None
    r = int(rows[j])
    text = c.text[r]
    items = getattr(problem.spec.controller, section, None) or []
    index = r if section == "rate_bounds" else \
        next((i for i, it in enumerate(items) if getattr(it, "expr", None) == text), None)
    where = f"controller.{section}[{index}]" if index is not None else f"controller.{section}"
    label = {"constraints": "the constraint", "terminal_constraints": "the terminal constraint",
             "rate_bounds": "the rate bound"}[section]
    return f"{label} '{text}'", where


def _variable_bound(problem, name: str, j: int, upper: bool) -> tuple[str, str] | None:
    cm = problem.controller_model
    side = "max" if upper else "min"
    if name == "x":
        var, section = cm.states[j], "states"
    elif name == "z":
        var, section = cm.algebraic[j], "algebraic"
    else:
        return None
    lb, ub = cm.bounds[name]
    value = ub[j] if upper else lb[j]
    op = "<=" if upper else ">="
    return f"the bound {var} {op} {value:g}", f"model.{section}.{var}.{side}"


def _soft_max(problem, kind: str, j: int) -> tuple[str, str] | None:
    """A soft constraint's slack variable ('s' + its block kind) beyond its soft.max."""
    found = _lookup(problem, kind[1:])
    if found is None:
        return None
    section, c, mask = found
    soft = np.flatnonzero(mask & c.soft)
    if j >= len(soft):
        return None
    r = int(soft[j])
    items = getattr(problem.spec.controller, section, None) or []
    index = r if section == "rate_bounds" else \
        next((i for i, it in enumerate(items) if getattr(it, "expr", None) == c.text[r]), None)
    return f"the soft constraint '{c.text[r]}' beyond its largest slack {c.soft_max[r]:g}", \
        f"controller.{section}[{index}].soft.max"


def _describe(problem, where: str, kind: str, j: int, upper: bool):
    if where == "w":
        if kind.startswith("s"):
            return _soft_max(problem, kind, j)
        return _variable_bound(problem, kind, j, upper)
    if kind == "xbound":  # single shooting: the state bounds as rows, over the bounded states
        lb, ub = problem.controller_model.bounds["x"]
        bounded = np.flatnonzero(np.isfinite(lb) | np.isfinite(ub))
        return _variable_bound(problem, "x", int(bounded[j]), upper)
    return _constraint_row(problem, kind, j)


def _stages(ks: list[int]) -> str:
    ks = sorted(set(ks))
    if len(ks) == 1:
        return f"k = {ks[0]}"
    if ks == list(range(ks[0], ks[-1] + 1)):
        return f"k = {ks[0]}..{ks[-1]}"
    return "k = " + ", ".join(map(str, ks[:6])) + (", ..." if len(ks) > 6 else "")


def _kind(label_kind: str) -> str:
    """The kind of a label without its scenario node ('path.2' -> 'path')."""
    return str(label_kind).split(".", 1)[0]


def _elastic(tr, w0: np.ndarray, p: np.ndarray):
    """Solve the feasibility problem; returns (status, success, relaxations) with relaxations a list of
    (where 'g' or 'w', index, amount in the variable's units, upper side, on the edge: within 1e-6 of the
    bound's size, which a solver's tolerance forgives)."""
    w, g, P = tr.nlp["x"], tr.nlp["g"], tr.nlp["p"]
    scale = np.asarray(getattr(tr, "w_scale", np.ones(len(tr.lbw))), float)
    eg = [i for i, (_, kind, _) in enumerate(tr.g.labels) if _kind(kind) not in STRUCTURAL]
    hg = [i for i, (_, kind, _) in enumerate(tr.g.labels) if _kind(kind) in STRUCTURAL]
    ew = [i for i, (_, kind, _) in enumerate(tr.w.labels)
          if _kind(kind) not in HARD_VARIABLES and (np.isfinite(tr.lbw[i]) or np.isfinite(tr.ubw[i]))]
    n = len(eg) + len(ew)
    lo, hi = ca.MX.sym("s_lo", n), ca.MX.sym("s_hi", n)
    rows = ca.vertcat(g[hg] if hg else ca.MX(0, 1), (ca.vertcat(g[eg] if eg else ca.MX(0, 1), w[ew] if ew else
                                                                ca.MX(0, 1))) + lo - hi)
    lbr = np.concatenate([tr.lbg[hg], tr.lbg[eg], tr.lbw[ew]])
    ubr = np.concatenate([tr.ubg[hg], tr.ubg[eg], tr.ubw[ew]])
    weight = np.concatenate([np.ones(len(eg)), scale[ew]])
    lbw, ubw = tr.lbw.copy(), tr.ubw.copy()
    lbw[ew], ubw[ew] = -np.inf, np.inf
    opts = {"print_time": False, "error_on_fail": False,
            "ipopt": {"print_level": 0, "sb": "yes", "max_iter": 3000, "tol": 1e-9,
                      "bound_relax_factor": 0.0}}  # exact bounds: IPOPT's default 1e-8 moved 140 by 1.4e-6
    nlp = {"x": ca.vertcat(w, lo, hi), "p": P, "f": ca.dot(ca.DM(weight), lo + hi), "g": rows}
    try:
        solver = ca.nlpsol("feasibility", "ipopt", nlp, {**opts, "expand": not tr.uses_rootfinder})
    except RuntimeError:  # a function that cannot be expanded
        solver = ca.nlpsol("feasibility", "ipopt", nlp, opts)
    gval = np.array(ca.Function("g", [w, P], [g])(w0, p)).ravel()
    val = np.concatenate([gval[eg], w0[ew]])
    lb_e, ub_e = lbr[len(hg):], ubr[len(hg):]
    start = np.concatenate([np.clip(w0, lbw, ubw), np.maximum(lb_e - val, 0),
                            np.maximum(val - ub_e, 0)])
    sol = solver(x0=start, p=p, lbx=np.concatenate([lbw, np.zeros(2 * n)]),
                 ubx=np.concatenate([ubw, np.full(2 * n, np.inf)]), lbg=lbr, ubg=ubr)
    stats = solver.stats()
    x = np.array(sol["x"]).ravel()
    s_lo, s_hi = x[len(w0):len(w0) + n], x[len(w0) + n:]
    out = []
    for m, (where, i) in enumerate([("g", i) for i in eg] + [("w", i) for i in ew]):
        unit = 1.0 if where == "g" else scale[i]
        bound = (ubr if s_hi[m] > s_lo[m] else lbr)[len(hg) + m]
        amount, size = max(s_lo[m], s_hi[m]) * unit, 1.0 + abs(bound * unit)
        if amount > EDGE * size:  # below 1e-6 of the bound's size: on the edge, reported apart
            out.append((where, i, float(amount), bool(s_hi[m] > s_lo[m]), bool(amount <= 1e-6 * size)))
    return str(stats.get("return_status")), bool(stats.get("success")), out


def _outside(problem, x: np.ndarray) -> list[dict]:
    """The measured states outside their own bounds (by more than round-off)."""
    cm = problem.controller_model
    lb, ub = cm.bounds["x"]
    out = []
    for j, v in enumerate(np.asarray(x, float)):
        for side, bound, over in (("max", ub[j], v - ub[j]), ("min", lb[j], lb[j] - v)):
            if over > 1e-9 * (1.0 + abs(bound)):
                out.append({"state": cm.states[j], "value": float(v), "side": side, "bound": float(bound),
                            "spec": f"model.states.{cm.states[j]}.{side}"})
    return out


def diagnose_step(problem, controller, k: int, t: float, x: np.ndarray) -> dict | None:
    """The likely cause of the failed solve of step ``k`` (at time ``t``) from the measured state ``x``, with
    the parameters that solve had (None for a controller without an NLP):
    {step, t, feasible, causes: [{what, spec, needs, stages}], outside: [{state, value, side, bound, spec}],
    words}."""
    tr = getattr(controller, "tr", None)
    w0 = getattr(controller, "last_solution", None)
    if tr is None or w0 is None or not hasattr(tr, "nlp") or problem.objective is None or \
            not hasattr(controller, "last_parameters"):
        return None
    found = _diagnosis(problem, tr, np.asarray(w0, float), controller.last_parameters())
    outside = _outside(problem, x)
    found.update(step=int(k), t=float(t), outside=outside)
    if outside:
        said = "; ".join(f"{o['state']} = {o['value']:.6g} is {'above' if o['side'] == 'max' else 'below'} its "
                         f"{o['side']} {o['bound']:g} ({o['spec']})" for o in outside)
        found["words"] = f"the measured state is outside its bounds: {said}; {found['words']}"
    return found


def _diagnosis(problem, tr, w0: np.ndarray, p: np.ndarray) -> dict:
    """{feasible, causes, words} of the NLP at parameters ``p``, its feasibility solve started at ``w0``."""
    try:
        status, ok, relaxed = _elastic(tr, w0, p)
    except RuntimeError as e:  # an evaluation error at the failed point: no diagnosis, say so
        return {"feasible": None, "causes": [], "words": f"the feasibility check could not run ({str(e)[:120]})"}
    if not ok:
        return {"feasible": None, "causes": [], "words": f"the feasibility check did not converge ({status})"}
    causes = _grouped(problem, tr, [r[:4] for r in relaxed if not r[4]])
    if not causes:
        edge = _grouped(problem, tr, [r[:4] for r in relaxed if r[4]])
        words = "a point that keeps every bound and constraint exists (a feasibility solve found one): the " \
            "problem is feasible from x0, and the solver stopped for the reason its status gives"
        if edge:
            missed = _listed(edge, " at {k} by {by}")
            words = f"feasible only on the edge: the closest point still misses {missed}, within 1e-6 of its " \
                "size; with no room inside the bounds an interior-point solver such as IPOPT (its bounds kept " \
                "exactly) can report the problem infeasible. A soft constraint in place of the bound, or a " \
                "margin, gives it room"
        return {"feasible": True, "causes": [], "edge": edge, "words": words}
    return {"feasible": False, "causes": causes,
            "words": "likely cause: " + _listed(causes) + ", with the inputs within their bounds"}


def _grouped(problem, tr, relaxed: list) -> list[dict]:
    """The relaxations grouped by the spec row they belong to, the largest first: [{what, spec, needs, stages}]."""
    groups: dict = {}
    for where, i, amount, upper in relaxed:
        k, kind, j = (tr.g.labels if where == "g" else tr.w.labels)[i]
        described = _describe(problem, where, _kind(kind), j, upper)
        what, spec = described if described is not None else (f"a {kind} row of the NLP", None)
        entry = groups.setdefault((what, spec), {"what": what, "spec": spec, "needs": 0.0, "stages": []})
        entry["needs"] = max(entry["needs"], amount)
        entry["stages"].append(int(k))
    for c in groups.values():
        c["stages"] = sorted(set(c["stages"]))
    return sorted(groups.values(), key=lambda e: -e["needs"])


def _listed(causes: list[dict], how: str = " cannot be met at {k}: it is off by {by}") -> str:
    parts = [f"{c['what']}" + (f" ({c['spec']})" if c["spec"] else "") +
             how.format(k=_stages(c["stages"]), by=f"{c['needs']:.4g}") for c in causes[:3]]
    return "; ".join(parts) + (f" (and {len(causes) - 3} more)" if len(causes) > 3 else "")
