"""The report's names and units of the plant's signals (issue 15): from the spec when the report
has one, else from the gain file (``GainSet.states`` ..., ``units``), else the defaults x1.., u1..,
y1... The pendulum's equation tags ((33)-(35)) are printed only for the pendulum's spec.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..formats.gainfile import GainSet
from ..sim.setup import SimSetup, default_setup, is_paper_shaped, setup_from_spec

PENDULUM = "pendulum_manipulator"


def is_pendulum(gs: GainSet, spec: Any = None) -> bool:
    """The paper's pendulum (spec ``plant.type: pendulum_manipulator``, or a gain file of that
    kind; a file without the kind: one of the pendulum's layout)."""
    if spec is not None:
        return spec.plant.kind == PENDULUM
    return gs.plant_kind == PENDULUM or (not gs.plant_kind and is_paper_shaped(gs))


def report_setup(gs: GainSet, spec: Any = None) -> SimSetup:
    """Signal names and units: the spec's (when its shapes are the gain file's), else the gain
    file's (:func:`wncs_design.sim.setup.default_setup`)."""
    if spec is not None and spec.plant.C.shape == np.shape(gs.C) \
            and spec.plant.Bd.shape == np.shape(gs.Bd):
        return setup_from_spec(spec)
    return default_setup(gs)


def tag(gs: GainSet, spec: Any, text: str) -> str:
    """``text`` (a pendulum equation tag such as ", (35)") for the pendulum, else ""."""
    return text if is_pendulum(gs, spec) else ""


def _rms_key(su: SimSetup, j: int) -> list[str]:
    sig = su.tracked[j]
    return [sig.key("rms_tracking"), "rms_tracking" + (f"_{sig.unit}" if sig.unit else "")]


def figure_columns(su: SimSetup) -> list[tuple[str, list[str]]]:
    """(header, candidate RUN.h5 keys) of a run's figures: rms tracking per tracked output,
    max |y| per measured output that is not tracked, max |u| per input (sim.simulate's keys)."""
    cols: list[tuple[str, list[str]]] = []
    for j, sig in enumerate(su.tracked):
        cols.append(("rms tracking" + ("" if len(su.tracked) == 1 else f" {sig.name}")
                     + (f" [{sig.unit}]" if sig.unit else ""), _rms_key(su, j)))
    tracked = {s.name for s in su.tracked}
    for sig in su.outputs:
        if sig.name not in tracked:
            cols.append((f"max |{sig.name}|" + (f" [{sig.unit}]" if sig.unit else ""),
                         [sig.key("max_abs")]))
    for sig in su.inputs:
        cols.append((f"max |{sig.name}|" + (f" [{sig.unit}]" if sig.unit else ""),
                     [sig.key("max_abs"), "max_abs_u"] if len(su.inputs) == 1 else [sig.key("max_abs")]))
    return cols


def figure_value(attrs: dict, keys: list[str]) -> Any:
    """The first of ``keys`` present in a run's attributes (None if none)."""
    return next((attrs[k] for k in keys if k in attrs), None)


def figures_text(attrs: dict, su: SimSetup, fmt: Any) -> str:
    """"rms tracking 0.1234 deg, max |alpha| 0.5 deg, max |u| 0.2 deg" of one run."""
    parts = []
    for head, keys in figure_columns(su):
        name, _, unit = head.partition(" [")
        parts.append(f"{name} {fmt(figure_value(attrs, keys), 4)}" + (f" {unit[:-1]}" if unit else ""))
    return ", ".join(parts)


def response_panels(run: dict, gs: GainSet, su: SimSetup) -> tuple[dict, dict]:
    """The panels of a run's response figure, in display units: each measured output that is
    not tracked, each input, each tracked output against its reference, and a zoom on the first
    tracked one. Returns (panels: name -> label -> values, units: name -> unit)."""
    C = np.atleast_2d(np.asarray(gs.C, float))
    Ct = np.atleast_2d(np.asarray(gs.C_track, float))
    tracked = {s.name for s in su.tracked}
    panels: dict[str, dict[str, np.ndarray]] = {}
    units: dict[str, str] = {}
    ref = np.asarray(run["reference"], dtype=float)
    ref = ref.reshape(len(ref), -1)
    for name, c in run["controllers"].items():
        x = np.asarray(c["x"], dtype=float)
        u = np.asarray(c["u"], dtype=float).reshape(len(x), -1)
        lab = name + ("" if c.get("attrs", {}).get("stable", True) else " (diverged)")
        for i, sig in enumerate(su.outputs):
            if sig.name not in tracked:
                panels.setdefault(sig.name, {})[lab] = x @ C[i] / sig.per_unit
                units[sig.name] = sig.unit
        for j, sig in enumerate(su.inputs):
            panels.setdefault(sig.name, {})[lab] = u[:, j] / sig.per_unit
            units[sig.name] = sig.unit
        for j, sig in enumerate(su.tracked):
            panels.setdefault(sig.name, {})[lab] = x @ Ct[j] / sig.per_unit
            units[sig.name] = sig.unit
    for j, sig in enumerate(su.tracked):
        if sig.name in panels and j < ref.shape[1]:
            panels[sig.name]["reference"] = ref[:, j] / sig.per_unit
    if su.tracked and su.tracked[0].name in panels:
        first = su.tracked[0].name
        panels[f"{first} (zoom)"] = panels[first]
        units[f"{first} (zoom)"] = units[first]
    return panels, {k: v for k, v in units.items() if v}
