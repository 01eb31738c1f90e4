"""`wncs check`'s outputs: the human-readable table and JUnit XML of a ``check.CheckResult``."""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any
from xml.sax.saxutils import escape, quoteattr

from .._util.atomic import write_text

if TYPE_CHECKING:
    from .check import CheckResult
    from .items import CheckItem


def format_table(res: CheckResult) -> str:
    """Human-readable lines: one per check, FAIL first-class."""
    lines = []
    w = max(len(i.name) for i in res.items)
    for i in res.items:
        tag = "ok  " if i.ok else "FAIL"
        if i.kind == "info":
            tag = "info"
        lines.append(f"{tag}  {i.name:<{w}}  {i.message}")
    failed = res.failed
    lines.append("all margins hold" if not failed else
                 "FAILED: " + ", ".join(i.name for i in failed))
    return "\n".join(lines)


def junit_xml(res: CheckResult, suite: str = "wncs check") -> str:
    """JUnit XML: one testcase per check (info items are passing cases), failures with text."""
    cases = []
    for i in res.items:
        body = ""
        if not i.ok:
            body = (f"<failure message={quoteattr(i.message)} type=\"MarginRegression\">"
                    f"{escape(_detail(i))}</failure>")
        cases.append(f'    <testcase classname="wncs.check" name={quoteattr(i.name)} '
                     f'time="0">{body}</testcase>' if body else
                     f'    <testcase classname="wncs.check" name={quoteattr(i.name)} time="0"/>')
    n_fail = len(res.failed)
    file = res.margins.file or ""
    return (
        '<?xml version="1.0" encoding="UTF-8"?>\n'
        f'<testsuites name={quoteattr(suite)} tests="{len(res.items)}" failures="{n_fail}" '
        f'errors="0" time="{res.wall_s:.3f}">\n'
        f'  <testsuite name={quoteattr(suite)} tests="{len(res.items)}" failures="{n_fail}" '
        f'errors="0" skipped="0" time="{res.wall_s:.3f}">\n'
        f'    <properties><property name="gains" value={quoteattr(file)}/>'
        f'<property name="baseline" value={quoteattr((res.baseline.file or "") if res.baseline else "")}/>'
        f"</properties>\n"
        + "\n".join(cases) + "\n  </testsuite>\n</testsuites>\n"
    )


def _detail(i: CheckItem) -> str:
    def f(v: Any) -> str:
        if isinstance(v, float):
            return "nan" if math.isnan(v) else f"{v:.6g}"
        return str(v)

    return f"value={f(i.value)} limit={f(i.limit)} baseline={f(i.baseline)}: {i.message}"


def write_junit(path: str | os.PathLike, res: CheckResult) -> Path:
    """Write the JUnit XML atomically."""
    write_text(path, junit_xml(res))
    return Path(path)
