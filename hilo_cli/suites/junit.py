"""JUnit XML of a suite run (what every CI system reads): one testsuite, one testcase per spec, a failure for a
regression or a failed run, an error for a spec error."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path


def write_junit(path: Path, results: list[tuple], seconds: float) -> None:
    """``results``: (name, verdict 'pass' | 'fail' | 'error', message, seconds) per spec."""
    fails = sum(1 for r in results if r[1] == "fail")
    errors = sum(1 for r in results if r[1] == "error")
    root = ET.Element("testsuites", tests=str(len(results)), failures=str(fails), errors=str(errors),
                      time=f"{seconds:.3f}")
    suite = ET.SubElement(root, "testsuite", name="hilo suite", tests=str(len(results)), failures=str(fails),
                          errors=str(errors), skipped="0", time=f"{seconds:.3f}")
    for name, verdict, message, secs in results:
        case = ET.SubElement(suite, "testcase", classname="hilo.suite", name=name, time=f"{secs:.3f}")
        if verdict in ("fail", "error"):
            tag = "failure" if verdict == "fail" else "error"
            el = ET.SubElement(case, tag, message=message[:500], type="regression" if tag == "failure" else
                               "spec_error")
            el.text = message
    ET.indent(root)
    path.write_bytes(ET.tostring(root, encoding="utf-8", xml_declaration=True))
