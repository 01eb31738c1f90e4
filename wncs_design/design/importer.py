"""Import gains given elsewhere into a gain file: a gains YAML (like ``specs/paper_gains.yaml``)
or a MATLAB .mat file. F1 and H0 are derived by (10)-(11) when absent; when given they are kept
and their distance from the derived values is recorded in the provenance.

Gains YAML keys: ``plant_spec`` (path, relative to the YAML), ``F0`` (m, n), ``G`` (m, q),
``K`` (n, p), optional ``F1``, ``H0``, ``d_m``, ``d_M``, ``source``. A .mat file holds variables
of the same names (and may hold Ad, Bd, C, C_track, h, L to stand alone without a spec).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from ..errors import DataError, SpecError
from ..formats.gainfile import GainSet, check_gainset, provenance
from ..lti.servo import servo_F1_H0
from ..spec.loader import _check_keys, _Ctx, _integer, _matrix, load_spec, read_yaml
from .gainset import signal_fields

GAINS_YAML_KEYS = {"source", "plant_spec", "d_m", "d_M", "F0", "F1", "G", "H0", "K", "note"}


def import_gains(path: str | Path, spec_path: str | Path | None = None) -> GainSet:
    """Read gains from YAML or .mat; the plant comes from ``spec_path`` or the file's plant_spec."""
    path = Path(path)
    if not path.exists():
        raise DataError("no such file", file=str(path))
    if path.suffix.lower() == ".mat":
        raw, ctx = _read_mat(path), None
    else:
        value, ctx, _ = read_yaml(path)
        if not isinstance(value, dict):
            raise SpecError("expected a mapping of gains (F0, G, K, ...)", file=str(path))
        _check_keys(ctx, "", value, GAINS_YAML_KEYS, {"F0", "G", "K"})
        raw = value
    if spec_path is None and "plant_spec" in raw:
        sp = Path(str(raw["plant_spec"]))
        spec_path = sp if sp.is_absolute() else path.parent / sp
    if spec_path is not None:
        spec = load_spec(spec_path)
        plant = spec.plant.build()
        Ad, Bd, C, C_track, h, L = plant.Ad, plant.Bd, plant.C, plant.C_track, plant.h, plant.L
        d_m_default = spec.design.d_m
    elif all(k in raw for k in ("Ad", "Bd", "C", "h", "L")):
        spec = None
        Ad, Bd, C = (np.atleast_2d(np.asarray(raw[k], float)) for k in ("Ad", "Bd", "C"))
        C_track = np.atleast_2d(np.asarray(raw.get("C_track", C[:1]), float))
        h, L = float(np.squeeze(raw["h"])), int(np.squeeze(raw["L"]))
        d_m_default = L
    else:
        raise DataError("no plant: give --spec SPEC or a plant_spec key in the file",
                        file=str(path), field="plant_spec")
    n, m = Bd.shape
    p, q = C.shape[0], C_track.shape[0]

    def mat(key: str, shape: tuple[int, int]) -> np.ndarray:
        if ctx is not None:
            return _matrix(ctx, key, raw[key], shape)
        a = np.atleast_2d(np.asarray(raw[key], float))
        if a.shape != shape:
            raise DataError(f"expected shape {shape}, got {a.shape}", file=str(path), field=key)
        return a

    F0 = mat("F0", (m, n))
    G = mat("G", (m, q))
    K = mat("K", (n, p))
    F1_d, H0_d = servo_F1_H0(Ad, Bd, C_track, F0)
    facts: dict[str, Any] = {"imported_from": str(path), "source": str(raw.get("source", ""))}
    F1 = mat("F1", (q, n)) if "F1" in raw else F1_d
    H0 = mat("H0", (m, q)) if "H0" in raw else H0_d
    facts["F1_origin"] = "file" if "F1" in raw else "derived (11)"
    facts["H0_origin"] = "file" if "H0" in raw else "derived (10)"
    facts["F1_rel_diff_from_derived"] = float(np.abs(F1 - F1_d).max() / np.abs(F1_d).max())
    facts["H0_rel_diff_from_derived"] = float(np.abs(H0 - H0_d).max() / np.abs(H0_d).max())

    def integer(key: str, default: int) -> int:
        if key not in raw:
            return default
        if ctx is not None:
            return _integer(ctx, key, raw[key], minimum=0)
        return int(np.squeeze(raw[key]))

    d_m = integer("d_m", d_m_default)
    d_M = integer("d_M", d_m)
    gs = GainSet(Ad=Ad, Bd=Bd, C=C, C_track=C_track, F0=F0, F1=F1, G=G, H0=H0, K=K, h=h, L=L,
                 d_m=d_m, d_M=d_M,
                 certificate={"certified": False, "claimed_d_M": d_M,
                              "note": "imported; not verified (run wncs certify)"},
                 tuning={}, provenance=provenance(spec, **facts),
                 **(signal_fields(spec) if spec is not None else {}))
    return check_gainset(gs, file=str(path))


def _read_mat(path: Path) -> dict:
    from scipy.io import loadmat

    try:
        d = loadmat(str(path))
    except Exception as e:  # scipy raises several types for foreign files
        raise DataError(f"not a readable MATLAB .mat file ({type(e).__name__})",
                        file=str(path)) from None
    return {k: v for k, v in d.items() if not k.startswith("__")}


__all__ = ["import_gains", "_Ctx"]
