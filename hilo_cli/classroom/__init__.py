"""Classroom grading (`hilo grade`): an assignment (a spec with open keys and a rubric), students' submissions
checked against what it fixes, each run in a sandboxed process with CPU, wall-clock and memory limits, and
scored by the rubric from the results it wrote (docs/classroom.md)."""
