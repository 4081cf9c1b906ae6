"""How solve times grow with the problem (issue 15): the chain of masses of bench/chain_spec.py for M masses
(2 M states, ceil(M / 2) inputs) and horizons N, in hilo's linear and nonlinear MPC modes and in peers
(bench/peers/chain.py), in one interleaved run.

    bench/.venv/bin/python bench/scaling.py                      # the whole default sweep (~20 min, 2 cores)
    bench/.venv/bin/python bench/scaling.py --only lmpc --sizes 2,4,8 --horizons 20
    bench/.venv/bin/python bench/scaling.py --report              # table and plot from the stored results

Problems: M = 2, 4, 8, 16, 32 at N = 20 (states 4..64), and N = 10, 20, 40, 80 at 16 and 64 states (--nsweep
8,32 masses). Each contender of a problem is set up once (the first-run time: generation and compilation
included, with an empty compile cache for the run unless --keep-cache), then the contenders run their closed
loops in turn, round after round (each loop from the displaced start, the controller reset first, on the one
exact zero-order-hold plant of the chain, --steps samples). A step's time is the whole call that turns x into
u (Python included); a contender's time is the median over rounds of each round's median step; the first solve
after setup is reported separately (cold). After the first round a contender runs more rounds only while its
loops have taken less than --budget seconds. A contender whose predicted loop (from its smaller problems,
along states or along N) would take longer than --max-loop seconds, or whose setup would take longer than
--max-setup seconds, is skipped there ('skip').

Same closed loop: the closed-loop cost (sum of x'Qx + u'Ru over the loop) of each contender against its
family's reference at the same (M, N): the exact sampled QP (reference OSQP) within 1e-6 relative, the NLPs on
Radau collocation (reference do-mpc) and on RK4 multiple shooting (reference rockit + fatrop) within 1e-3;
a cell that fails is marked '!'. A '*' marks a contender whose solver said it failed on some step.

Results are merged into bench/results/scaling.json (keyed by tool, M, N), so a part can be rerun; the table
bench/results/scaling.txt and the log-log plot bench/results/scaling.png are written from all stored results.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results"
STORE, TABLE, PLOT = RESULTS / "scaling.json", RESULTS / "scaling.txt", RESULTS / "scaling.png"
sys.path.insert(0, str(HERE / "peers"))

RK4 = ["model.discretization.method=rk4"]


@dataclass(frozen=True)
class Contender:
    name: str
    group: str  # lmpc, nmpc or peers (--only)
    family: str  # whose closed loop it must match: qp, colloc or rk4
    make: object  # (Chain, steps) -> controller


def _hilo(controller, overrides):
    def make(ch, steps):
        import chain
        return chain.HiloChain(ch, controller, overrides, steps)
    return make


def _peer(cls_name):
    def make(ch, steps):
        import chain
        return getattr(chain, cls_name)(ch)
    return make


CONTENDERS = [
    Contender("hilo lmpc default", "lmpc", "qp", _hilo("lmpc", [])),
    Contender("hilo lmpc daqp", "lmpc", "qp", _hilo("lmpc", ["controller.solver.name=daqp"])),
    Contender("hilo lmpc osqp", "lmpc", "qp", _hilo("lmpc", ["controller.solver.name=osqp"])),
    Contender("hilo lmpc hpipm", "lmpc", "qp", _hilo("lmpc", ["controller.solver.name=hpipm"])),
    Contender("hilo lmpc generated", "lmpc", "qp", _hilo("lmpc", ["controller.solver.name=generated"])),
    Contender("hilo nmpc default", "nmpc", "colloc", _hilo("nmpc", [])),
    Contender("hilo nmpc ipopt", "nmpc", "colloc", _hilo("nmpc", ["controller.solver.name=ipopt"])),
    Contender("hilo nmpc sqp compiled rk4", "nmpc", "rk4",
              _hilo("nmpc", RK4 + ["controller.solver.name=sqpmethod", "controller.solver.compile=true"])),
    Contender("hilo nmpc fatrop rk4", "nmpc", "rk4", _hilo("nmpc", RK4 + ["controller.solver.name=fatrop"])),
    Contender("OSQP sparse", "peers", "qp", _peer("OsqpChain")),
    Contender("HPIPM (CasADi)", "peers", "qp", _peer("HpipmChain")),
    Contender("do-mpc colloc3 IPOPT", "peers", "colloc", _peer("DoMpcChain")),
    Contender("rockit fatrop rk4", "peers", "rk4", _peer("RockitChain")),
]
REFERENCE = {"qp": "OSQP sparse", "colloc": "do-mpc colloc3 IPOPT", "rk4": "rockit fatrop rk4"}
TOLERANCE = {"qp": 1e-6, "colloc": 1e-3, "rk4": 1e-3}


def key(tool, M, N):
    return f"{tool}|{M}|{N}"


def predicted(store, tool, M, N, field):
    """The field (ms a step, or setup s) of tool at (M, N) from its nearest smaller problems along N (same M)
    or along states (same N): a power law through the last two, growing at least linearly (through one point:
    N^2 or states^3); None without any."""
    axes = [(lambda r: r["M"] == M and r["N"] < N, lambda r: r["N"], N, 2.0),
            (lambda r: r["N"] == N and r["M"] < M, lambda r: 2 * r["M"], 2 * M, 3.0)]
    for same, size_of, size, guess in axes:
        pts = sorted((size_of(r), r[field]) for r in store.values()
                     if r["tool"] == tool and r["status"] == "ok" and r.get(field) and same(r))
        if not pts:
            continue
        e = guess
        if len(pts) >= 2:
            (a, ta), (b, tb) = pts[-2], pts[-1]
            e = max(1.0, float(np.log(tb / ta) / np.log(b / a)))
        b, tb = pts[-1]
        return tb * (size / b) ** e
    return None


def closed_loop(ctrl, ch, steps):
    ctrl.reset()
    x, cost, times, failed = ch.x0.copy(), 0.0, [], 0
    for _ in range(steps):
        t = time.perf_counter()
        u = ctrl.step(x)
        times.append(time.perf_counter() - t)
        failed += ctrl.ok() is False
        cost += ch.stage_cost(x, u)
        x = ch.plant(x, u)
    return times, cost, failed


def run_problem(M, N, contenders, args, store, commit):  # long: set up, rounds, bookkeeping of one problem
    import chain

    ch = chain.Chain(M, N)
    live, out = {}, {}
    for c in contenders:
        rec = {"tool": c.name, "family": c.family, "M": M, "N": N, "nx": ch.nx, "nu": ch.nu, "commit": commit,
               "steps": args.steps, "status": "ok", "note": ""}
        step_ms, setup_s = predicted(store, c.name, M, N, "median_ms"), predicted(store, c.name, M, N, "setup_s")
        limits = [args.max_loop, args.max_setup]
        smaller = [r for r in store.values() if r["tool"] == c.name and r["status"] == "skip" and r["commit"] == commit
                   and r["M"] <= M and r["N"] <= N and (r["M"], r["N"]) != (M, N)
                   and all(a >= b for a, b in zip(r.get("limits", [0, 0]), limits))]
        if smaller:
            r = min(smaller, key=lambda r: (r["M"], r["N"]))
            rec.update(status="skip", note=f"skipped at the smaller {2 * r['M']} states, N {r['N']}")
        elif step_ms is not None and step_ms * args.steps / 1e3 > args.max_loop:
            rec.update(status="skip", note=f"predicted {step_ms:.0f} ms a step")
        elif setup_s is not None and setup_s > args.max_setup:
            rec.update(status="skip", note=f"predicted setup {setup_s:.0f} s")
        if rec["status"] == "skip":
            rec["limits"] = limits
            out[c.name] = rec
            continue
        t0 = time.perf_counter()
        try:
            ctrl = c.make(ch, args.steps)
        except Exception as e:  # a mode that cannot take the problem is reported, not fatal
            rec.update(status="error", note=str(e).strip().splitlines()[0][:160] if str(e).strip() else repr(e))
            out[c.name] = rec
            print(f"  {c.name:30s} setup failed: {rec['note']}", flush=True)
            continue
        rec["setup_s"] = time.perf_counter() - t0
        live[c.name], out[c.name] = ctrl, rec
        rec["round_ms"], rec["spent_s"] = [], 0.0
    for r in range(args.rounds):
        names = list(live) if r % 2 == 0 else list(reversed(live))
        for name in names:
            rec, ctrl = out[name], live[name]
            if r > 0 and rec["spent_s"] > args.budget:
                continue
            try:
                times, cost, failed = closed_loop(ctrl, ch, args.steps)
            except Exception as e:
                rec.update(status="error", note="in the loop: " + (str(e).strip().splitlines() or [repr(e)])[0][:150])
                del live[name]
                continue
            rec["spent_s"] += sum(times)
            rec["round_ms"].append(1e3 * statistics.median(times))
            if r == 0:
                rec.update(first_ms=1e3 * times[0], cost=cost, failed_steps=failed,
                           mode=getattr(ctrl, "mode", lambda: "")())
            elif abs(cost - rec["cost"]) > 1e-9 * abs(rec["cost"]):
                rec["note"] = (rec["note"] + " " if rec["note"] else "") + "rounds differ"
        if not live:
            break
    for name, rec in out.items():
        if rec["status"] == "ok":
            rec["median_ms"] = statistics.median(rec["round_ms"])
        print(f"  {name:30s} " + (f"setup {rec['setup_s']:7.2f} s  first {rec['first_ms']:9.3f} ms  median "
                                  f"{rec['median_ms']:9.3f} ms  ({len(rec['round_ms'])} rounds)  cost "
                                  f"{rec['cost']:.10g}  failed {rec['failed_steps']}  {rec.get('mode', '')}"
                                  if rec["status"] == "ok" else f"{rec['status']}: {rec['note']}"), flush=True)
    return out


def preload(picked) -> None:
    """Import every module the picked contenders use, so no first-run setup time holds an import."""
    import importlib

    mods = ["chain", "osqp", "hilo_cli.loop.problem", "hilo_cli.control.lmpc", "hilo_cli.control.nmpc",
            "hilo_cli.control.generated", "hilo_cli.control.compiled_nmpc"]
    mods += ["do_mpc"] if any(c.name.startswith("do-mpc") for c in picked) else []
    mods += ["rockit"] if any(c.name.startswith("rockit") for c in picked) else []
    sys.path.insert(0, str(HERE.parent))
    for m in mods:
        try:
            importlib.import_module(m)
        except ImportError:
            pass


def problems(args):
    out = [(M, 20) for M in args.sizes]
    for M in args.nsweep:
        out += [(M, N) for N in args.horizons if N != 20 or M not in args.sizes]
    return sorted(set(out), key=lambda p: (p[1] != 20, p[0], p[1]))


def check(store, rec):
    """(relative difference to the family's reference, passed) or None without a reference."""
    ref = store.get(key(REFERENCE[rec["family"]], rec["M"], rec["N"]))
    if ref is None or ref["status"] != "ok" or rec["status"] != "ok":
        return None
    d = abs(rec["cost"] - ref["cost"]) / abs(ref["cost"])
    return d, d <= TOLERANCE[rec["family"]]


def exponent(points):
    pts = [(x, y) for x, y in points if y]
    if len(pts) < 2:
        return None
    x, y = np.log([p[0] for p in pts]), np.log([p[1] for p in pts])
    return float(np.polyfit(x, y, 1)[0])


def cell(store, tool, M, N, field="median_ms", fmt="{:.3g}"):
    rec = store.get(key(tool, M, N))
    if rec is None:
        return "-"
    if rec["status"] != "ok":
        return rec["status"]
    text = fmt.format(rec[field])
    c = check(store, rec)
    if c is not None and not c[1]:
        text += "!"
    if rec.get("failed_steps"):
        text += "*"
    return text


def table(store, header, rows, cols, value):
    widths = [max(len(header[0]), *(len(r) for r in rows))] + [10] * (len(header) - 1)
    lines = ["  ".join(h.rjust(w) if i else h.ljust(w) for i, (h, w) in enumerate(zip(header, widths)))]
    for r in rows:
        vals = [value(r, c) for c in cols]
        lines.append("  ".join([r.ljust(widths[0])] + [v.rjust(w) for v, w in zip(vals, widths[1:])]))
    return lines


def report(store, meta):  # long: the text of every table, written in one place
    tools = [c.name for c in CONTENDERS if any(r["tool"] == c.name for r in store.values())]
    sizes = sorted({r["M"] for r in store.values() if r["N"] == 20})
    nsweep = sorted({r["M"] for r in store.values() if r["N"] != 20})
    horizons = sorted({r["N"] for r in store.values() if r["M"] in nsweep})

    def ok(t, M, N):
        rec = store.get(key(t, M, N)) or {}
        return rec.get("median_ms") if rec.get("status") == "ok" else None

    L = ["Chain of masses: how solve times grow (bench/scaling.py; issue 15)", ""]
    L += [f"hilo commit(s): {', '.join(sorted({r['commit'] for r in store.values()}))}"]
    L += [f"runs: {m}" for m in meta.get("runs", [])]
    L += ["M masses between walls, unit springs, forces on masses 1, 3, ..., |u| <= 0.5, |p| <= 4, dt 0.5, Q = I, "
          "R = I, P = DARE;", f"closed loops of {next(iter(store.values()))['steps']} steps from the displaced "
          "start on the exact sampled plant; interleaved rounds.",
          "Cells: ms a step (median over rounds of each round's median; the whole call, Python included).",
          "'!' closed-loop cost off its family's reference (QP 1e-6 vs OSQP, collocation 1e-3 vs do-mpc, RK4 "
          "1e-3 vs rockit+fatrop),", "'*' some step's solver reported failure, skip: predicted beyond the "
          "run's limits, error: see the notes.", ""]
    hdr = ["tool"] + [f"{2 * M} st" for M in sizes]
    L += [f"== ms per step, N = 20 (states {2 * sizes[0]}..{2 * sizes[-1]}) ==" if sizes else "== N = 20 =="]
    lines = table(store, hdr + ["exp all", "exp 8-64"], tools, sizes + ["e", "e8"],
                  lambda t, M: (fmt_e(exponent([(2 * m, ok(t, m, 20)) for m in sizes])) if M == "e" else
                                fmt_e(exponent([(2 * m, ok(t, m, 20)) for m in sizes if m >= 4])) if M == "e8"
                                else cell(store, t, M, 20)))
    L += lines + ["", "== first-run setup s (generation and compilation included), N = 20 =="]
    L += table(store, hdr, tools, sizes, lambda t, M: cell(store, t, M, 20, "setup_s", "{:.2f}")) + [""]
    L += ["== first solve after setup (cold) ms, N = 20 =="]
    L += table(store, hdr, tools, sizes, lambda t, M: cell(store, t, M, 20, "first_ms")) + [""]
    for M in nsweep:
        L += [f"== ms per step over N at {2 * M} states =="]
        L += table(store, ["tool"] + [f"N {N}" for N in horizons] + ["exp N"], tools, horizons + ["e"],
                   lambda t, N, M=M: fmt_e(exponent([(n, ok(t, M, n)) for n in horizons])) if N == "e"
                   else cell(store, t, M, N)) + [""]
        L += [f"-- setup s over N at {2 * M} states --"]
        L += table(store, ["tool"] + [f"N {N}" for N in horizons], tools, horizons,
                   lambda t, N, M=M: cell(store, t, M, N, "setup_s", "{:.2f}")) + [""]
    L += ["== closed-loop checks (cost relative to the family's reference) =="]
    fails, passed, notes = [], 0, []
    for rec in sorted(store.values(), key=lambda r: (r["N"], r["M"], r["tool"])):
        c = check(store, rec)
        if c is not None:
            if c[1]:
                passed += 1
            else:
                fails.append(f"  FAIL {rec['tool']} at {rec['nx']} states, N {rec['N']}: cost {rec['cost']:.10g}, "
                             f"{c[0]:.2e} relative to {REFERENCE[rec['family']]}")
        if rec["status"] != "ok" or rec.get("failed_steps") or rec.get("note"):
            notes.append(f"  {rec['tool']} at {rec['nx']} states, N {rec['N']}: {rec['status']}"
                         + (f", {rec['failed_steps']} failed steps" if rec.get("failed_steps") else "")
                         + (f": {rec['note']}" if rec.get("note") else ""))
    L += [f"  {passed} contender runs match their reference"] + (fails or ["  no failures"]) + [""]
    L += ["== hilo's modes as they reported them (at states/N) =="]
    modes = {}
    for r in sorted(store.values(), key=lambda r: (r["N"], r["M"])):
        if r.get("mode"):
            modes.setdefault((r["tool"], r["mode"]), []).append(f"{r['nx']}/{r['N']}")
    L += [f"  {t}: {m}: {' '.join(at)}" for (t, m), at in sorted(modes.items())] + [""]
    L += ["== notes =="] + (notes or ["  none"])
    return "\n".join(L) + "\n"


def fmt_e(e):
    return "-" if e is None else f"{e:.2f}"


def plot(store):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    nsweep = sorted({r["M"] for r in store.values() if r["N"] != 20})
    fig, axes = plt.subplots(1, 1 + len(nsweep), figsize=(6 + 5 * len(nsweep), 5.5), squeeze=False)
    cmap = plt.get_cmap("tab20")
    panels = [("M", 20)] + [("N", M) for M in nsweep]
    for i, c in enumerate(CONTENDERS):
        style = dict(color=cmap(i % 20), marker="o" if c.group != "peers" else "s",
                     linestyle={"lmpc": "-", "nmpc": "-.", "peers": "--"}[c.group], label=c.name)
        for ax, (axis, fixed) in zip(axes[0], panels):
            recs = sorted((r for r in store.values() if r["tool"] == c.name and r["status"] == "ok"
                           and (r["N"] if axis == "M" else r["M"]) == fixed), key=lambda r: (r["M"], r["N"]))
            pts = [(2 * r["M"] if axis == "M" else r["N"], r["median_ms"]) for r in recs]
            if pts:
                ax.loglog(*zip(*pts), **style)
            bad = [p for p, r in zip(pts, recs) if (check(store, r) or (0, True))[1] is False]
            if bad:
                ax.loglog(*zip(*bad), "x", color="red", markersize=12, markeredgewidth=2)
    axes[0][0].set(xlabel="states (N = 20)", ylabel="ms per closed-loop step", title="growth in states")
    for ax, M in zip(axes[0][1:], nsweep):
        ax.set(xlabel="horizon N", title=f"growth in N at {2 * M} states")
    for ax, (axis, fixed) in zip(axes[0], panels):
        ticks = sorted({2 * r["M"] if axis == "M" else r["N"] for r in store.values()
                        if (r["N"] if axis == "M" else r["M"]) == fixed})
        ax.set_xticks(ticks, [str(t) for t in ticks])
        ax.minorticks_off()
        ax.set_yscale("log")
        ax.grid(True, which="major", alpha=0.3)
    axes[0][-1].legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0),
                       title="red x: closed loop off its reference", title_fontsize=7)
    fig.tight_layout()
    fig.savefig(PLOT, dpi=120)


def ints(text):
    return [int(v) for v in text.split(",") if v.strip()]


def main() -> None:  # long: the options and the sweep
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", choices=["lmpc", "nmpc", "peers"], action="append")
    ap.add_argument("--tools", help="comma-separated name prefixes, e.g. 'hilo lmpc,OSQP'")
    ap.add_argument("--sizes", type=ints, default=[2, 4, 8, 16, 32], help="masses at N = 20")
    ap.add_argument("--nsweep", type=ints, default=[8, 32], help="masses of the N sweep")
    ap.add_argument("--horizons", type=ints, default=[10, 20, 40, 80])
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--budget", type=float, default=6.0, help="s of loops after which a contender stops its rounds")
    ap.add_argument("--max-loop", type=float, default=90.0, help="skip a predicted closed loop longer than this (s)")
    ap.add_argument("--max-setup", type=float, default=60.0, help="skip a predicted setup longer than this (s)")
    ap.add_argument("--keep-cache", action="store_true", help="use hilo's compile cache (no first-run times)")
    ap.add_argument("--fresh", action="store_true", help="forget the stored results first")
    ap.add_argument("--report", action="store_true", help="only write the table and plot from the stored results")
    args = ap.parse_args()
    warnings.filterwarnings("ignore")
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    store, meta = {}, {}
    if STORE.exists() and not args.fresh:
        saved = json.loads(STORE.read_text())
        store, meta = saved["results"], saved.get("meta", {})
    if not args.report:
        cache = None if args.keep_cache else tempfile.mkdtemp(prefix="hilo-scaling-cache-")
        if cache:
            os.environ["HILO_CACHE_DIR"] = cache
        commit = subprocess.run(["git", "-C", str(HERE.parent), "log", "--format=%h", "-1"], capture_output=True,
                                text=True).stdout.strip() or "?"
        dirty = subprocess.run(["git", "-C", str(HERE.parent), "status", "--porcelain", "--untracked-files=no",
                                "hilo_cli"], capture_output=True, text=True).stdout.strip()
        commit += " + uncommitted changes in hilo_cli" if dirty else ""
        picked = [c for c in CONTENDERS if (not args.only or c.group in args.only) and (
            not args.tools or any(c.name.lower().startswith(t.strip().lower()) for t in args.tools.split(",")))]
        preload(picked)
        t_run = time.perf_counter()
        try:
            for M, N in problems(args):
                print(f"\n== {M} masses ({2 * M} states), N {N} ==", flush=True)
                for name, rec in run_problem(M, N, picked, args, store, commit).items():
                    store[key(name, M, N)] = rec
                STORE.write_text(json.dumps({"results": store, "meta": meta}, indent=1))
        finally:
            if cache:
                shutil.rmtree(cache, ignore_errors=True)
        wall = time.perf_counter() - t_run
        what = " ".join(sys.argv[1:]) or "(default)"
        meta.setdefault("runs", []).append(f"{time.strftime('%Y-%m-%d %H:%M')} {commit}: {what}, {wall / 60:.1f} min")
        STORE.write_text(json.dumps({"results": store, "meta": meta}, indent=1))
    if store:
        TABLE.write_text(report(store, meta))
        plot(store)
        print("\n" + TABLE.read_text())


if __name__ == "__main__":
    main()
