"""What grading writes, as one folder (written beside its place and swapped in, as hilo's results are):

    scores.csv                        student, file, status, total, max_points, then the points of each criterion
    feedback/<student>.md             per student: what passed, what failed (the value against the bound), and
                                      the spec's errors at file:line:column where it did not validate
    gradescope/<student>/results.json with --format gradescope: Gradescope's autograder results (score, tests with
                                      name, score, max_score, output, visibility; hidden criteria after_due_date)

Nothing in it depends on timing or on the order in which submissions finished."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

from hilo_cli.classroom.assignment import Assignment
from hilo_cli.classroom.grading import STATUS_WORDS, StudentResult
from hilo_cli.output.folder import check_target, staged

FORMATS = ("csv", "gradescope")


def _pts(v: float) -> str:
    return f"{v:g}"


def scores_csv(assignment: Assignment, results: list[StudentResult]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["student", "file", "status", "total", "max_points"] + [c.label for c in assignment.rubric])
    for r in results:
        w.writerow([r.student, r.file, r.status, _pts(r.total), _pts(assignment.max_points)]
                   + [_pts(s.points) for s in r.scored])
    return buf.getvalue()


def feedback(assignment: Assignment, r: StudentResult, show_hidden: bool = False) -> str:
    """A student's feedback, as Markdown. Hidden criteria show only their name and points (unless
    ``show_hidden``)."""
    shown = [s for s in r.scored if show_hidden or not s.hidden]
    hidden = [s for s in r.scored if not (show_hidden or not s.hidden)]
    got, out_of = sum(s.points for s in shown), sum(s.max_points for s in shown)
    lines = [f"# {assignment.title}: {r.student}", "", f"Submission: `{r.file}`", "",
             f"**{_pts(got)} of {_pts(out_of)} points**" + (" (the hidden criteria are not counted here)"
                                                           if hidden else ""), ""]
    if r.status != "graded":
        lines += [f"Not graded: {STATUS_WORDS.get(r.status, r.status)}.", ""]
    if r.messages:
        lines += ["```"] + r.messages + ["```", ""]
    if r.status in ("graded", "run_failed"):
        for s, c in zip(r.scored, assignment.rubric):
            if s.hidden and not show_hidden:
                continue
            mark = "PASS" if s.passed else "FAIL"
            lines.append(f"- {mark} `{s.label}` ({_pts(s.points)} of {_pts(s.max_points)}): {s.text}"
                         + (f". {c.message}" if not s.passed and c.message else ""))
        for s in hidden:
            lines.append(f"- hidden `{s.label}` ({_pts(s.max_points)} points): its result is shown after the due date")
        lines.append("")
    elif r.status in ("refused", "spec_error"):
        lines += [f"The assignment lets you set: {', '.join('.'.join(p) for p in assignment.open_keys)}. "
                  "Fix what the lines above point at and submit again.", ""]
    return "\n".join(lines)


def gradescope(assignment: Assignment, r: StudentResult) -> dict:
    """Gradescope's results.json for one student."""
    head = [] if r.status == "graded" else [f"Not graded: {STATUS_WORDS.get(r.status, r.status)}."]
    tests = [{"name": s.label, "score": s.points, "max_score": s.max_points,
              "output": ("passed: " if s.passed else "failed: ") + s.text
              + (f". {c.message}" if not s.passed and c.message else ""),
              "visibility": "after_due_date" if s.hidden else "visible"}
             for s, c in zip(r.scored, assignment.rubric)]
    return {"score": r.total, "output": "\n".join(head + r.messages), "visibility": "visible", "tests": tests}


def write_grades(out_dir: Path, assignment: Assignment, results: list[StudentResult], fmt: str = "csv",
                 show_hidden: bool = False) -> Path:
    """Writes the grades folder (a new one, or one that hilo wrote before; see output/folder.py)."""
    out_dir = check_target(out_dir, earlier=lambda folder: False)
    with staged(out_dir) as tmp:
        (tmp / "scores.csv").write_text(scores_csv(assignment, results), encoding="utf-8")
        (tmp / "feedback").mkdir()
        for r in results:
            (tmp / "feedback" / f"{r.student}.md").write_text(feedback(assignment, r, show_hidden), encoding="utf-8")
            if fmt == "gradescope":
                (tmp / "gradescope" / r.student).mkdir(parents=True)
                (tmp / "gradescope" / r.student / "results.json").write_text(
                    json.dumps(gradescope(assignment, r), indent=2) + "\n", encoding="utf-8")
        return out_dir
