"""summary.json's solver mode: which solver gave a closed loop's steps (NMPC), and the steps whose first
solver failed and IPOPT solved from the same start (``solver.name: auto``'s fallbacks)."""

from __future__ import annotations

from hilo_cli.loop.closed_loop import LoopResult


def solver_mode(res: LoopResult) -> dict:
    """{solver_mode, fallbacks, fallback_steps}; empty for controllers that do not say their mode. A loop
    whose mode changed (auto gave up on its fast mode) lists each mode with the step it began at."""
    if not res.infos or not any(i.mode for i in res.infos):
        return {}
    runs: list[tuple[int, str]] = []  # (first step, mode); a step's mode is its first solver's
    for k, info in enumerate(res.infos):
        if not runs or runs[-1][1] != info.mode:
            runs.append((k, info.mode))
    mode = runs[0][1] if len(runs) == 1 else ", then ".join(f"{m} from step {k}" for k, m in runs)
    steps = [k for k, info in enumerate(res.infos) if info.fallback]
    return {"solver_mode": mode, "fallbacks": len(steps), "fallback_steps": steps}


def mode_words(summ: dict) -> str:
    """The terminal summary line's part: ', sqpmethod compiled (multiple shooting), 2 fallbacks to IPOPT'."""
    if "solver_mode" not in summ:
        return ""
    n = summ["fallbacks"]
    return f", {summ['solver_mode']}" + (f", {n} fallback{'s' if n != 1 else ''} to IPOPT" if n else "")
