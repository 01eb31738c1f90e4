"""Identification at the spec level: the logs a spec names (or the command line gives), the fit
of (31) for the spec's plant, and the copy of the spec with the identified a1, a2, b1, L and a
provenance block (comments and layout kept, checked to load back with exactly those values).
"""

from __future__ import annotations

from pathlib import Path

from ..errors import SolverError, SpecError
from .fit import IdentResult, identify
from .joint import PARAMS

#: The joint-angle column of model (31) in logs (state ``theta`` of (32)).
JOINT_OUTPUT = "theta"


def _joint_plant(spec) -> None:
    if spec.plant.kind != "pendulum_manipulator":
        raise spec.error("plant.type", "identify fits the joint model (31) of the "
                         "'pendulum_manipulator' template (plant.params a1, a2, b1); got "
                         f"{spec.plant.kind!r}")


def read_spec_logs(spec, paths: list | None = None, *, resample: bool = False) -> list:
    """Read the logs (``paths``, else the spec's ``logs:``) against the spec's h and outputs."""
    from ..formats.iolog import read_log

    _joint_plant(spec)
    paths = list(paths) if paths else list(spec.logs)
    if not paths:
        raise spec.error("logs", "no logs given: name LOG files or list them under logs:")
    allowed = tuple(o for o in spec.plant.outputs if o != JOINT_OUTPUT)
    return [read_log(p, required=(JOINT_OUTPUT,), allowed=allowed, h=spec.plant.h,
                     resample=resample) for p in paths]


def identify_spec(spec, logs: list, **kw) -> IdentResult:
    """Identify (31) from validated :class:`~wncs_design.formats.iolog.IOLog` logs of ``spec``'s plant.

    L defaults to plant.L; the spec's a1, a2, b1 serve as an alternative starting point.
    Keyword arguments go to :func:`identify`.
    """
    _joint_plant(spec)
    prm = spec.plant.params
    kw.setdefault("prior", (prm["a1"], prm["a2"], prm["b1"]))
    return identify([lg.experiment(JOINT_OUTPUT) for lg in logs], spec.plant.L, **kw)


def _fmt(v: float) -> str:
    return f"{float(v):.10g}"


def _replace_scalar(lines: list[str], lineno: int | None, key: str, value: str) -> bool:
    """Replace the scalar after ``key:`` on 1-based line ``lineno``, keeping its comment."""
    import re

    if lineno is None or not 1 <= lineno <= len(lines):
        return False
    m = re.match(rf"^(\s*{re.escape(key)}\s*:\s*)([^\s#{{\[][^#]*?)(\s*(#.*)?)$",
                 lines[lineno - 1])
    if not m:
        return False
    tail = m.group(3)
    if tail.strip():  # keep the comment's column where there is room
        comment = tail.lstrip()
        width = len(m.group(2)) + len(tail) - len(comment)
        tail = " " * max(width - len(value), 1) + comment
    lines[lineno - 1] = m.group(1) + value + tail
    return True


def _indent(s: str) -> int:
    return len(s) - len(s.lstrip(" "))


def _key_line(lines: list[str], value_line: int | None, key: str) -> int | None:
    """0-based line of ``key:`` whose value starts on 1-based ``value_line`` (the loader
    records where a mapping's value begins, which is the key's own line or one after it)."""
    import re

    if value_line is None:
        return None
    pat = re.compile(rf"^\s*{re.escape(key)}\s*:")
    for i in range(min(value_line, len(lines)) - 1, -1, -1):
        if pat.match(lines[i]):
            return i
        if lines[i].strip() and not lines[i].lstrip().startswith("#") and i < value_line - 1:
            return None
    return None


def _block_end(lines: list[str], start: int) -> int:
    """0-based index one past the block that begins at 0-based line ``start``."""
    ind = _indent(lines[start])
    end = start + 1
    last = start + 1
    while end < len(lines):
        s = lines[end]
        if s.strip() and not s.lstrip().startswith("#"):
            if _indent(s) <= ind:
                break
            last = end + 1
        end += 1
    return last


def identified_provenance(spec, result: IdentResult, logs: list, holdout: float) -> dict:
    """The provenance block written with the identified spec (plain YAML types only)."""
    import datetime as _dt
    import platform

    from .. import __version__

    prm = spec.plant.params
    w = result.whiteness
    return {
        "identify": {
            "tool": "wncs",
            "tool_version": __version__,
            "time_utc": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
            "python": platform.python_version(),
            "method": result.method + f" (start: {result.arx['source']})",
            "model": "theta'' + a1 theta' + a2 theta = b1 u(t - L h), eq. (31), exact ZOH",
            "source_spec": str(spec.path.resolve()),
            "source_spec_sha256": spec.sha256,
            "logs": [{"file": str(Path(lg.path).resolve()), "sha256": lg.sha256,
                      "samples": int(lg.N), "resampled": bool(lg.resampled)} for lg in logs],
            "L": int(result.L),
            "L_estimated": bool(result.delay_estimated),
            "estimates": {k: {"value": float(getattr(result, k)),
                              "stderr": float(result.stderr[k]),
                              "ci95": [float(x) for x in result.ci95[k]]} for k in PARAMS},
            "nrmse_percent": float(result.nrmse_percent),
            "nrmse_on": result.nrmse_on,
            "holdout_fraction": float(holdout),
            "ljung_box_p": float(w["ljung_box_p"]),
            "residuals_white": bool(w["white"]),
            "cond": float(result.cond),
            "previous": {"a1": float(prm["a1"]), "a2": float(prm["a2"]),
                         "b1": float(prm["b1"]), "L": int(spec.plant.L)},
        }
    }


def _moved_paths(spec, out_dir: Path | None) -> dict[str, tuple[str, str]]:
    """Relative file paths of the spec (logs, network trace files) re-expressed relative to
    ``out_dir``, so the copy written there names the same files: field -> (old, new)."""
    import os

    moved: dict[str, tuple[str, str]] = {}
    if out_dir is None:
        return moved
    base = spec.path.parent.resolve()
    out_dir = out_dir.resolve()
    if base == out_dir:
        return moved
    fields = [(f"logs[{i}]", v) for i, v in enumerate(spec.raw.get("logs") or [])]
    net = spec.raw.get("network") or {}
    for i, nd in enumerate(net.get("nodes") or []):
        if isinstance(nd, dict) and isinstance(nd.get("trace"), dict):
            fields.append((f"network.nodes[{i}].trace.file", nd["trace"].get("file")))
    for f, v in fields:
        if isinstance(v, str) and not Path(v).is_absolute():
            moved[f] = (v, os.path.relpath(base / v, out_dir))
    return moved


def identified_spec_text(spec, result: IdentResult, prov: dict,
                         out_dir: Path | None = None) -> str:
    """The spec's text with plant.params a1, a2, b1, plant.L replaced and plant.provenance set.

    Relative paths (logs, network trace files) are rewritten relative to ``out_dir`` when the
    copy goes to another folder.

    Edits the original lines (comments and layout kept); falls back to a plain YAML dump of the
    edited document when the fields are not written one per line (flow style).
    """
    import yaml

    text = spec.path.read_text()
    lines = text.splitlines()
    ok = True
    for k in PARAMS:
        ok &= _replace_scalar(lines, spec.lines.get(f"plant.params.{k}"), k,
                              _fmt(getattr(result, k)))
    ok &= _replace_scalar(lines, spec.lines.get("plant.L"), "L", str(int(result.L)))
    # d_m defaults to L (the loop delay includes the plant's input delay): follow a new L
    d_raw = spec.raw.get("design") or {}
    move_dm = result.L != spec.plant.L and d_raw.get("d_m") == spec.plant.L
    if move_dm:
        ok &= _replace_scalar(lines, spec.lines.get("design.d_m"), "d_m", str(int(result.L)))
        rng = d_raw.get("d_M_range")
        if isinstance(rng, list) and len(rng) == 2 and rng[0] < result.L:
            ok = False  # a flow-style pair: rewrite through the YAML fallback below
    moved = _moved_paths(spec, out_dir)
    for f, (old, new) in moved.items():
        ln = spec.lines.get(f)
        if ln is not None and lines[ln - 1].count(old) == 1:
            lines[ln - 1] = lines[ln - 1].replace(old, new)
        else:
            ok = False
    i_plant = _key_line(lines, spec.lines.get("plant"), "plant")
    i_prov = _key_line(lines, spec.lines.get("plant.provenance"), "provenance")
    if "plant.provenance" in spec.lines and i_prov is None:
        ok = False
    if ok and i_plant is not None and _indent(lines[i_plant]) == 0:
        ind = _indent(lines[spec.lines["plant.h"] - 1]) if "plant.h" in spec.lines else 2
        dumped = yaml.safe_dump({"provenance": prov}, sort_keys=False,
                                default_flow_style=False, width=100)
        block = [" " * ind + s for s in dumped.rstrip("\n").splitlines()]
        if i_prov is not None:
            lines[i_prov:_block_end(lines, i_prov)] = block
        else:
            i_end = _block_end(lines, i_plant)
            lines[i_end:i_end] = block
        return "\n".join(lines) + "\n"
    raw = yaml.safe_load(text)
    for f, (_, new) in moved.items():
        if f.startswith("logs["):
            raw["logs"][int(f[5:-1])] = new
        else:
            raw["network"]["nodes"][int(f.split("[")[1].split("]")[0])]["trace"]["file"] = new
    raw["plant"]["params"].update({k: float(_fmt(getattr(result, k))) for k in PARAMS})
    raw["plant"]["L"] = int(result.L)
    raw["plant"]["provenance"] = prov
    if move_dm:
        raw["design"]["d_m"] = int(result.L)
        rng = raw["design"].get("d_M_range")
        if isinstance(rng, list) and len(rng) == 2 and rng[0] < result.L:
            raw["design"]["d_M_range"] = [int(result.L), max(int(rng[1]), int(result.L))]
    return yaml.safe_dump(raw, sort_keys=False, default_flow_style=False, width=100)


def write_identified_spec(spec, result: IdentResult, logs: list, out: str | Path,
                          holdout: float = 0.3) -> Path:
    """Write a copy of ``spec`` with the identified parameters (atomically) and check it loads
    with :func:`wncs_design.spec.loader.load_spec` with exactly the written values before it replaces
    ``out``."""
    from .._util.atomic import atomic_path
    from ..spec.loader import load_spec

    prov = identified_provenance(spec, result, logs, holdout)
    out = Path(out)
    text = identified_spec_text(spec, result, prov, out.parent)
    with atomic_path(out, suffix=".yaml") as tmp:
        tmp.write_text(text)
        try:
            back = load_spec(tmp)
        except SpecError as e:
            raise SpecError(f"the identified spec would not load: {e.message.replace(str(tmp), '')}",
                            file=str(out)) from None
        got = [back.plant.params[k] for k in PARAMS]
        want = [float(_fmt(getattr(result, k))) for k in PARAMS]
        if got != want or back.plant.L != result.L:
            raise SolverError(f"internal: written spec reads back {got}, L={back.plant.L}; "
                              f"expected {want}, L={result.L}")
        # the copy names the same log files as the source (resolved from its own folder)
        if [p.resolve() for p in back.logs] != [p.resolve() for p in spec.logs]:
            raise SolverError(f"internal: written spec names logs {back.logs}, expected "
                              f"{spec.logs}")
    return out
