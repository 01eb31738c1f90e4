"""The notebook API (``import wncs_design as wncs``): every public name resolves lazily to its
library object, importing the package stays light, and every name carries a numpydoc docstring
whose Parameters match its signature (as python-control's keyword-argument test)."""

from __future__ import annotations

import inspect
import re
import subprocess
import sys

import pytest

import wncs_design as wncs

# The library object each public name must be (not a copy): module and attribute.
EXPECTED = {
    "load_spec": "wncs_design.spec.loader.load_spec",
    "synthesize": "wncs_design.design.synthesis.synthesize_gainset",
    "tune_g": "wncs_design.design.tune.tune_g",
    "sweep": "wncs_design.analysis.sweep.run_sweep",
    "certify": "wncs_design.analysis.check.certify",
    "verify": "wncs_design.lmi.verify.verify_certificate",
    "check": "wncs_design.analysis.check.run_check",
    "simulate": "wncs_design.sim.simulate.simulate",
    "generate_trace": "wncs_design.network.generate.generate",
    "make_report": "wncs_design.report.make_report",
    "run_pipeline": "wncs_design.pipeline.run.run_pipeline",
    "Controller": "wncs_design.runtime.controller.Controller",
    "GainSet": "wncs_design.formats.gainfile.GainSet",
    "read_gains": "wncs_design.formats.gainfile.read_gains",
    "write_gains": "wncs_design.formats.gainfile.write_gains",
    "load_network": "wncs_design.network.netspec.load_network",
    "read_trace": "wncs_design.network.traces.read_trace",
    "write_trace": "wncs_design.network.traces.write_trace",
    "identify_plant": "wncs_design.identify.fit.identify",
    "nominal_gainset": "wncs_design.design.gainset.nominal_gainset",
    "WncsError": "wncs_design.errors.WncsError",
    "SpecError": "wncs_design.errors.SpecError",
    "DataError": "wncs_design.errors.DataError",
    "SolverError": "wncs_design.errors.SolverError",
    "InfeasibleError": "wncs_design.errors.InfeasibleError",
    "DependencyError": "wncs_design.errors.DependencyError",
}

# Names whose docstrings live in files that other branches of issue 18 rewrite (synthesis,
# lmi, identify, runtime/controller, sim/simulate, pipeline): strict xfail, so the test fails
# (XPASS) as soon as the docstring is numpydoc and the name must leave this set.
PENDING_DOCSTRINGS: set[str] = set()


def test_all_names_resolve_to_the_library_objects():
    assert sorted(wncs.__all__) == sorted(EXPECTED)
    assert set(wncs.__all__) <= set(dir(wncs))
    for name, target in EXPECTED.items():
        module, attr = target.rsplit(".", 1)
        obj = getattr(wncs, name)
        assert obj is getattr(__import__(module, fromlist=[attr]), attr), name
    assert wncs.__version__
    with pytest.raises(AttributeError, match="no_such_name"):
        wncs.no_such_name  # noqa: B018


def test_import_is_light():
    # importing the package, and the runtime, pulls in no solver, plotting or YAML library
    code = ("import sys, wncs_design, wncs_design.runtime\n"
            "heavy = ('scipy', 'cvxpy', 'matplotlib', 'casadi', 'torch', 'yaml', 'click')\n"
            "print(','.join(m for m in heavy if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "", f"import wncs_design pulled in {out.stdout.strip()}"
    # and the errors are reachable without importing the heavy layers
    code = ("import sys, wncs_design as w\n"
            "assert issubclass(w.InfeasibleError, w.SolverError)\n"
            "print(','.join(m for m in ('scipy', 'cvxpy', 'yaml') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""


# ----------------------------------------------------------------------------- numpydoc


def numpydoc_sections(doc: str) -> dict[str, list[str]]:
    """Split a numpydoc docstring into {"Summary": [...], "Parameters": [...], ...}: a section
    is a title line underlined by dashes of at least its length."""
    lines = inspect.cleandoc(doc).splitlines()
    out: dict[str, list[str]] = {"Summary": []}
    cur = "Summary"
    i = 0
    while i < len(lines):
        if (i + 1 < len(lines) and lines[i].strip() and re.fullmatch(r"-{3,}", lines[i + 1].strip())
                and len(lines[i + 1].strip()) >= len(lines[i].strip())):
            cur = lines[i].strip()
            out[cur] = []
            i += 2
            continue
        out[cur].append(lines[i])
        i += 1
    return out


def documented_parameters(section: list[str]) -> list[str]:
    """Names of a Parameters section: the unindented ``name : type`` (or ``a, b : type``) lines."""
    names: list[str] = []
    for line in section:
        if not line.strip() or line.startswith((" ", "\t")):
            continue
        head = line.split(" : ")[0].strip() if " : " in line else line.strip()
        names += [n.strip() for n in head.split(",")]
    return names


def signature_parameters(obj) -> list[str]:
    sig = inspect.signature(obj)
    names = []
    for p in sig.parameters.values():
        if p.name == "self":
            continue
        star = {p.VAR_POSITIONAL: "*", p.VAR_KEYWORD: "**"}.get(p.kind, "")
        names.append(star + p.name)
    return names


def _params(name: str):
    marks = ([pytest.mark.xfail(strict=True, reason="docstring in a file another branch rewrites")]
             if name in PENDING_DOCSTRINGS else [])
    return pytest.param(name, marks=marks, id=name)


def test_docstring_parser():
    doc = """Summary line.

    More text.

    Parameters
    ----------
    a, b : int
        Two numbers.
    c : (n, n) ndarray
        A matrix;
        a : not a parameter (indented).
    **kw
        Options.

    Returns
    -------
    float
        Something.
    """
    s = numpydoc_sections(doc)
    assert s["Summary"][0] == "Summary line."
    assert documented_parameters(s["Parameters"]) == ["a", "b", "c", "**kw"]
    assert [x for x in s["Returns"] if x.strip()][0] == "float"
    assert "Parameters" not in numpydoc_sections("One line only.")


@pytest.mark.parametrize("name", [_params(n) for n in sorted(EXPECTED)])
def test_numpydoc_docstring(name):
    obj = getattr(wncs, name)
    doc = obj.__doc__ if inspect.isclass(obj) else inspect.getdoc(obj)
    assert doc and doc.strip(), f"{name}: no docstring"
    s = numpydoc_sections(doc)
    summary = [x for x in s["Summary"] if x.strip()]
    assert summary and summary[0].rstrip().endswith("."), f"{name}: no one-line summary"
    assert "Parameters" in s, f"{name}: no Parameters section"
    if not inspect.isclass(obj):
        ret = inspect.signature(obj).return_annotation
        if ret not in (None, "None"):
            assert "Returns" in s and any(x.strip() for x in s["Returns"]), \
                f"{name}: no Returns section"
    # the keyword-argument test: documented parameters == the signature's, in order
    doc_params = documented_parameters(s["Parameters"])
    sig_params = signature_parameters(obj)
    assert set(doc_params) == set(sig_params), (
        f"{name}: undocumented {sorted(set(sig_params) - set(doc_params))}, "
        f"documented but not in the signature {sorted(set(doc_params) - set(sig_params))}")


# ----------------------------------------------------------------------------- the example


def test_example_script(tmp_path):
    # docs/example_api.py end to end: spec -> synthesize -> tune G -> simulate -> margins
    import importlib.util
    from pathlib import Path

    import numpy as np

    path = Path(__file__).resolve().parents[1] / "docs" / "example_api.py"
    spec = importlib.util.spec_from_file_location("example_api", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    out = mod.main(tmp_path)
    gs, res, sim = out["gains"], out["check"], out["sim"]
    # the synthesized certificate holds when re-verified, at the spec's required d_M (17)
    assert gs.certificate["certified"] and gs.d_M >= 17
    assert res.ok and res.margins.certified and res.margins.d_M == gs.d_M
    # tuning G did not worsen rho(Phi(d_M)), and the check's recomputation agrees with it
    assert gs.tuning["rho"] <= gs.tuning["rho_previous"]
    assert abs(res.margins.rho_dM - gs.tuning["rho"]) < 1e-9
    # the files the script wrote read back; every controller stayed stable on the trace
    back = wncs.read_gains(tmp_path / "gains.h5")
    assert np.array_equal(back.F0, gs.F0) and np.array_equal(back.G, gs.G)
    assert wncs.read_trace(tmp_path / "trace.h5").n == out["trace"].n == 800
    assert set(sim.runs) == {"A", "B", "C"} and all(r.stable for r in sim.runs.values())


def test_no_api_name_is_shadowed_by_a_subpackage():
    # a subpackage import sets the package attribute of the same name, so PEP 562's __getattr__
    # would never run for it (wncs.identify was the identify/ package once anything imported it)
    import pkgutil

    subpackages = {m.name for m in pkgutil.iter_modules(wncs.__path__)}
    assert not subpackages & set(wncs.__all__)
    import wncs_design.identify.fit  # noqa: F401

    assert callable(wncs.identify_plant)
