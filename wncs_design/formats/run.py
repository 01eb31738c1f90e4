"""RUN.h5, the file of a closed-loop simulation (``wncs simulate``, ``wncs run``): schema "wncs-run/1".

Layout (written by ``write_run`` / ``write_output``, read by ``read_run``):
  attrs: schema, h [s], L, duration_s, seed, n_ticks, controllers (JSON list), split2,
         outputs (JSON: per measured output its name, unit, noise half-width and divergence
         limit in that unit), noise_<name>_<unit> and diverge_<name>_<unit> per output (e.g.
         noise_alpha_deg for the pendulum), trace (path or ""), gains (path or ""), predictors
         (JSON), provenance (JSON: tool version, time)
  t (N,) [s]; reference (N,) or (N, q) [model units] (per tracked output)
  delays/ca, sc1, cs2, sc2 (N,) int [samples], -1 = lost; delays/rtt_ms (N, 2) trace values
  controllers/<name>/  (name = law letter, e.g. "A")
      x (N, n) plant state [model units] (the spec's states); u, u_plant (N,) or (N, m) the
      command computed by the controller and the one acting [model units]; y_meas (N, p) the
      measured outputs with noise; alpha_meas (N,): only where the spec's second output is
      named alpha (the paper's Sensor2 row; readers of older files);
      H (N,) horizon used [samples]; Hhat (N, 2) predicted horizons; rtt (N, 2) measured RTT
      per node [samples] (eq. (3) age of the newest echo); xhat (N, n) estimate (16);
      xlaw (N, n) the state the law used (xhat[k+H] of (19), or law D's x_T);
      inside_region (N,) int8 runtime monitor: 1 = the tick's data ages inside the gain file's
      certified running-loop region, 0 = outside (always 0 without a certified region)
      attrs: law, stable (bool), diverged_at_s (NaN if stable), the figures keyed by the
             spec's names and units (rms_tracking_<unit>, max_abs_<name>_<unit>, ...),
             rejected, stale (packets dropped by eq. (3)),
             region_certified (bool), ticks_outside, longest_excursion (ticks), time_outside_s,
             longest_excursion_s (runtime/monitor.py)
  montecarlo/ (optional) attrs: results (JSON of the table, settings and per-run summaries)
  Values after divergence are NaN.

numpy and h5py only: the simulation's result (:class:`wncs_design.sim.simulate.SimResult`) is
written through the attributes the :class:`RunLike` protocol names, so this module does not
import the simulator.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from .._util.jsonio import jsonable
from .._util.limits import MAX_SAMPLES, dataset_values, text_attr
from ..errors import DataError

SCHEMA = "wncs-run/1"
#: elements of one per-controller dataset at most ((N, n) arrays: n = 8 states of N samples)
_MAX_ELEMENTS = 8 * MAX_SAMPLES

#: Per-controller datasets of controllers/<name>/.
RUN_ARRAYS = ("x", "u", "u_plant", "y_meas", "alpha_meas", "H", "Hhat", "rtt", "xhat", "xlaw",
              "inside_region")
#: Datasets of delays/.
DELAY_ARRAYS = ("ca", "sc1", "cs2", "sc2", "rtt_ms")


class RunLike(Protocol):
    """What ``write_run`` reads of a run (as :class:`wncs_design.sim.simulate.SimResult` has it):
    h [s], L [samples], t (N,), reference (N,), seed, diverge_deg, noise_deg, attrs (trace,
    gains, predictors), delays (the DELAY_ARRAYS and split2) and runs {name: object with the
    RUN_ARRAYS and ``summary()`` -> the controller's attrs}."""

    h: float
    L: int
    t: np.ndarray
    reference: np.ndarray
    delays: Any
    runs: Mapping[str, Any]
    seed: int
    diverge_deg: float
    noise_deg: float
    attrs: dict[str, Any]


def write_run(path: str | Path, res: RunLike) -> Path:
    """Write RUN.h5 (schema "wncs-run/1", layout in the module docstring) of ``res``, atomically."""
    import h5py

    from .. import __version__
    from .._util.atomic import atomic_path

    with atomic_path(path) as tmp, h5py.File(tmp, "w") as f:
        f.attrs["schema"] = SCHEMA
        f.attrs["h"] = res.h
        f.attrs["L"] = res.L
        f.attrs["n_ticks"] = len(res.t)
        f.attrs["duration_s"] = len(res.t) * res.h
        f.attrs["seed"] = res.seed
        f.attrs["controllers"] = json.dumps(list(res.runs))
        f.attrs["split2"] = res.delays.split2
        su = getattr(res, "setup", None)
        if su is not None:  # per output, named by the spec (sim.setup.SimSetup)
            outs = [{"name": sig.name, "unit": sig.unit, "noise": float(nz), "diverge": float(dv)}
                    for sig, nz, dv in zip(su.outputs, su.noise, su.diverge, strict=True)]
            f.attrs["outputs"] = json.dumps(outs)
            for sig, o in zip(su.outputs, outs, strict=True):
                f.attrs[sig.key("noise")] = o["noise"]
                f.attrs[sig.key("diverge")] = o["diverge"]
            names = [o["name"] for o in outs]
        else:
            f.attrs["diverge_deg"] = res.diverge_deg
            f.attrs["noise_deg"] = res.noise_deg
            names = ["", "alpha"]
        f.attrs["trace"] = str(res.attrs.get("trace", ""))
        f.attrs["gains"] = str(res.attrs.get("gains", ""))
        f.attrs["predictors"] = json.dumps(res.attrs.get("predictors", ""))
        import datetime

        f.attrs["provenance"] = json.dumps({"tool": "wncs", "version": __version__, "time":
                                            datetime.datetime.now(datetime.UTC).isoformat()})
        f["t"] = res.t
        f["reference"] = res.reference
        g = f.create_group("delays")
        for k in DELAY_ARRAYS:
            g[k] = getattr(res.delays, k)
        cg = f.create_group("controllers")
        for name, r in res.runs.items():
            sg = cg.create_group(name)
            for k in RUN_ARRAYS:
                if k == "alpha_meas" and (len(names) < 2 or names[1] != "alpha"):
                    continue
                if getattr(r, k, None) is not None:
                    sg.create_dataset(k, data=getattr(r, k), compression="gzip",
                                      compression_opts=1)
            for k, v in r.summary().items():
                sg.attrs[k] = v
    return Path(path)


def read_run(path: str | Path) -> dict[str, Any]:
    """Read RUN.h5 into a dict: attrs, t, reference, delays{...}, controllers{name: {arrays...,
    "attrs": {...}}}. Raises DataError naming the file and field when it is not a wncs run."""
    import h5py

    file = str(path)
    if not Path(path).exists():
        raise DataError("no such file (expected a wncs run file, HDF5)", file=file)
    try:
        f = h5py.File(path, "r")
    except OSError:
        raise DataError("not an HDF5 file (expected a wncs run file)", file=file) from None
    with f:
        schema = text_attr(f.attrs.get("schema"))
        if schema != SCHEMA:
            raise DataError(f"schema is {schema!r}, expected {SCHEMA!r}", file=file,
                            field="schema")
        try:
            out: dict[str, Any] = {"attrs": {k: _attr(v) for k, v in f.attrs.items()}}
        except (OSError, TypeError, ValueError) as e:
            raise DataError(f"unreadable attribute ({e})", file=file) from None
        for k in ("controllers", "predictors", "provenance"):
            try:
                out["attrs"][k] = json.loads(out["attrs"][k])
            except (KeyError, TypeError, ValueError, RecursionError):
                pass
        for k in ("t", "reference"):
            out[k] = dataset_values(f, k, file=file, as_float=False)
        t, ref = out["t"], out["reference"]
        if t.ndim != 1 or ref.ndim not in (1, 2) or ref.shape[:1] != t.shape:
            raise DataError(f"expected t of shape (N,) and reference of shape (N,) or (N, tracked "
                            f"outputs), got {t.shape} and {ref.shape}", file=file,
                            field="reference")
        out["delays"] = {k: dataset_values(g, k, file=file, field=f"delays/{k}", as_float=False)
                         for g in [_group(f, "delays", file)] for k in g}
        out["controllers"] = {}
        for name in _group(f, "controllers", file):
            g = _group(f["controllers"], name, file, f"controllers/{name}")
            d: dict[str, Any] = {k: dataset_values(g, k, file=file, field=f"controllers/{name}/{k}",
                                                   max_size=_MAX_ELEMENTS, as_float=False)
                                for k in g}
            d["attrs"] = {k: _attr(v) for k, v in g.attrs.items()}
            out["controllers"][name] = d
        if "montecarlo" in f:
            try:
                out["montecarlo"] = json.loads(f["montecarlo"].attrs["results"])
            except (KeyError, TypeError, ValueError, RecursionError, AttributeError):
                raise DataError("expected a group with a JSON attribute 'results'", file=file,
                                field="montecarlo") from None
    return out


def _group(node: Any, key: str, file: str, field: str | None = None) -> Any:
    import h5py

    g = node.get(key)
    if not isinstance(g, h5py.Group):
        raise DataError("missing group" if g is None else "expected a group", file=file,
                        field=field or key)
    return g


def _attr(v: Any) -> Any:
    if isinstance(v, bytes):
        return v.decode()
    if isinstance(v, np.generic):
        return v.item()
    return v

def write_output(path: str | Path, res: RunLike | None, mc: dict | None) -> Path:
    """RUN.h5 with a single run (``write_run``) and/or Monte Carlo results in group
    ``montecarlo`` (attr ``results``: JSON of the table, settings and per-run summaries)."""
    import h5py

    from .._util.atomic import atomic_path

    if res is not None:
        write_run(path, res)
        if mc is None:
            return Path(path)
    with atomic_path(path) as tmp:
        if res is not None:
            import shutil

            shutil.copyfile(path, tmp)
        with h5py.File(tmp, "a") as f:
            if "schema" not in f.attrs:
                f.attrs["schema"] = SCHEMA
                f.attrs["h"] = float("nan")
                f.attrs["controllers"] = json.dumps(mc["settings"]["controllers"])
                f["t"] = np.zeros(0)
                f["reference"] = np.zeros(0)
                f.create_group("delays")
                f.create_group("controllers")
            g = f.require_group("montecarlo")
            g.attrs["results"] = json.dumps(jsonable(mc))
    return Path(path)
