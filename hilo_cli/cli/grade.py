"""`hilo grade ASSIGNMENT SUBMISSIONS...`: a class's submissions checked against the assignment, each run in a
sandbox with time and memory limits, scored by the rubric (docs/classroom.md)."""

from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer

from hilo_cli.errors import Location, SpecError

NAME = "grade"


def command(assignment: Path = typer.Argument(..., help="The assignment file (YAML)."),
            submissions: List[Path] = typer.Argument(..., help="Submission files, or folders of them."),
            out: Optional[Path] = typer.Option(None, "--out", help="Grades folder. Default: grades/<assignment>/."),
            format_: str = typer.Option("csv", "--format", metavar="csv|gradescope",
                                        help="csv: scores.csv and feedback/<student>.md; gradescope: also "
                                             "gradescope/<student>/results.json."),
            jobs: int = typer.Option(1, "-j", "--jobs", min=1, max=256, help="Submissions graded at once."),
            show_hidden: bool = typer.Option(False, "--show-hidden", help="Show the hidden criteria in the "
                                                                          "feedback files (after the due date)."),
            quiet: bool = typer.Option(False, "--quiet", "-q", help="No line per student.")) -> None:
    """Grade submissions against an assignment.

    Each submission may set only the assignment's open keys; it is run in a separate process with the
    assignment's CPU, wall-clock and memory limits, and scored by the rubric from its trajectory.csv and
    summary.json. One broken or hostile submission gets zero points and a message, never stops the others.
    Writes scores.csv and feedback/<student>.md (and gradescope/<student>/results.json) to --out."""
    from hilo_cli.classroom.assignment import load_assignment
    from hilo_cli.classroom.grading import find_submissions, grade_all
    from hilo_cli.classroom.report import FORMATS, write_grades
    from hilo_cli.output.folder import check_target

    if format_ not in FORMATS:
        raise SpecError(f"unknown format '{format_}'", Location(f"--format {format_}"),
                        hint=f"one of {', '.join(FORMATS)}")
    task = load_assignment(assignment)
    out_dir = out if out is not None else Path("grades") / task.name
    check_target(out_dir, earlier=lambda folder: False)  # before grading: a folder hilo may not replace
    subs, skipped = find_submissions(submissions)
    for p in skipped:
        typer.echo(f"skipped {p}: not .yaml, .yml or .json", err=True)
    results = grade_all(task, subs, jobs)
    write_grades(out_dir, task, results, format_, show_hidden)
    if not quiet:
        for r in results:
            why = "" if r.status == "graded" else f" ({r.status}: {r.messages[0] if r.messages else ''})"
            typer.echo(f"{r.student}: {r.total:g} of {task.max_points:g}{why}")
        typer.echo(f"{len(results)} submissions graded -> {out_dir}")
