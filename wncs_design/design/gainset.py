"""Assemble a complete :class:`~wncs_design.formats.gainfile.GainSet` from a spec and a state feedback.

``gainset_from_F0`` is the one place where F1, H0 (10)-(11), the nominal G (9) and the Kalman
gain K (16) are derived for a given F0; synth-lmi, tune-g and the nominal design all use it.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..formats.gainfile import GainSet, provenance
from ..lti.kalman import steady_state_kalman
from ..lti.servo import design_servo
from ..spec.loader import SystemSpec


def gainset_from_F0(
    spec: SystemSpec,
    F0: np.ndarray | None = None,
    *,
    G: np.ndarray | None = None,
    d_M: int | None = None,
    certificate: dict | None = None,
    tuning: dict | None = None,
    **facts: Any,
) -> GainSet:
    """Gains for ``spec`` with state feedback ``F0`` (m, n) (default: the LQR gain of J1 (8)).

    G defaults to the LQR gain of J2 (9); K is the steady-state Kalman gain of (16) from the
    design's W, V. d_M defaults to d_m (nothing certified beyond the smallest delay).
    """
    plant = spec.plant.build()
    design = spec.design
    servo = design_servo(plant, design, F0=None if F0 is None else np.atleast_2d(F0))
    K = steady_state_kalman(plant.Ad, plant.Bd, plant.C, design.kalman_W, design.kalman_V)
    return GainSet(
        Ad=plant.Ad, Bd=plant.Bd, C=plant.C, C_track=plant.C_track,
        F0=servo.F0, F1=servo.F1, G=servo.G if G is None else np.atleast_2d(G), H0=servo.H0, K=K,
        h=plant.h, L=plant.L, d_m=design.d_m, d_M=design.d_m if d_M is None else int(d_M),
        certificate=dict(certificate or {}), tuning=dict(tuning or {}),
        provenance=provenance(spec, **facts), output_bounds=spec.plant.output_bounds,
        **signal_fields(spec),
    )


def signal_fields(spec: SystemSpec) -> dict[str, Any]:
    """The gain file's names, units, nodes and actuator limits from ``spec.plant`` (the
    :class:`GainSet` fields states, inputs, outputs, tracked, units, node_rows, u_min, u_max,
    u_rate, plant_kind), so that a gain file alone labels and limits the loop."""
    pl = spec.plant
    return {"states": tuple(pl.states), "inputs": tuple(pl.inputs), "outputs": tuple(pl.outputs),
            "tracked": tuple(pl.tracked), "units": dict(pl.units),
            "node_rows": tuple(tuple(r) for r in pl.node_rows), "u_min": pl.u_min,
            "u_max": pl.u_max, "u_rate": pl.u_rate, "plant_kind": pl.kind}


def nominal_gainset(spec: SystemSpec) -> GainSet:
    """The nominal (delay-unaware) two-DOF servo of a spec: no LMI, no delay certificate.

    Parameters
    ----------
    spec : SystemSpec
        A loaded spec (:func:`wncs_design.spec.loader.load_spec`): plant, LQR weights of
        J1 (8) and J2 (9), Kalman covariances (16).

    Returns
    -------
    GainSet
        LQR F0 (8), F1 and H0 (10)-(11), LQR G (9), Kalman K (16); d_M = d_m (nothing
        certified beyond the constant delay).
    """
    return gainset_from_F0(spec, None, method="nominal LQR (J1, J2), no delay certificate")
