"""``wncs run``: the whole pipeline, from a spec to the margin report, with a manifest.

Stages, in order (each calls the library function that owns it; their records, with the spec
sections, inputs, options and code each one hashes, are :data:`wncs_design.pipeline.stages.STAGES`):

============  ===================================================  ==========================
stage         does                                                 writes (in OUTDIR)
============  ===================================================  ==========================
identify      fit (31) from the spec's ``logs`` (only when named)   spec_identified.yaml
synth         delay-robust F0 by LMIs, certified d_M, F1, H0, G, K  gains_lmi.h5
tune          G minimizing rho(Phi(d_M)) of (15)                    gains_tuned.h5
kalman        steady-state Kalman gain K of (16) from the spec      gains.h5 (final)
              (law T deployed: the (beta W, V) gain maximising its
              certified input margin), law T certified
analyze       (d, H) sweep of rho(Phi) (15) and rho(Phi') (41)      sweep.h5
predictor     RTT predictor per node (selected on a generated       predictor.json,
              trace of the network), closed loop of law C           predictor.h5
simulate      controllers A, B, C on a trace of the spec's network  trace.h5, run.h5
report        margins (check), HTML + PDF report                    check.json, check.xml,
                                                                    report.html, report.pdf
============  ===================================================  ==========================

``OUTDIR/manifest.json`` (schema ``wncs-pipeline/1``) records per stage: the SHA-256 of its
inputs (the spec sections it reads, the files it reads, its options and the source of the code
it runs), its outputs with their SHA-256, status, wall time and facts. A stage is skipped when
its inputs hash as recorded, it finished before, and its outputs are still there unchanged;
a stage whose upstream output changed reruns, so a rerun with nothing changed only hashes files.
The manifest is rewritten (atomically) after every stage: an interrupted run resumes.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import importlib.util
import json
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .._util.atomic import make_folder, write_text
from .._util.hashing import sha256_file, sha256_obj
from .._util.jsonio import jsonable
from ..errors import DataError, InputError, WncsError
from . import stages as _stages

SCHEMA = "wncs-pipeline/1"
#: stage names in order (the records are in :mod:`wncs_design.pipeline.stages`)
STAGES = _stages.NAMES


@dataclass
class Options:
    """Options of ``wncs run`` (None: the spec's value or the default; the defaults each stage
    applies are in its record's ``options``, :data:`wncs_design.pipeline.stages.STAGES`)."""

    duration_s: float | None = None
    delays: str | None = None  # sweep delays "a:b"
    horizons: str | None = None  # sweep horizons "a:b"
    workers: int | None = None
    scheduler: str | None = None
    baseline: str | None = None
    progress: bool | None = None
    controllers: tuple[str, ...] | None = None
    predictors: str | None = None
    seed: int | None = None
    gains: str | None = None  # start from this gain file instead of the LMI synthesis
    solvers: tuple[str, ...] | None = None

    def get(self, name: str, stage: str) -> Any:
        """Option ``name`` of ``stage``: the value given, else the stage's default."""
        v = getattr(self, name)
        return _stages.stage(stage).options[name] if v is None else v


@dataclass
class StageRecord:
    name: str
    status: str  # done | skipped | failed | not run | not needed
    wall_s: float = 0.0
    message: str = ""


@dataclass
class PipelineResult:
    outdir: Path
    manifest: dict
    records: list[StageRecord] = field(default_factory=list)
    wall_s: float = 0.0

    @property
    def ok(self) -> bool:
        return all(r.status in ("done", "skipped", "not needed") for r in self.records)

    def summary_line(self) -> str:
        ran = [r.name for r in self.records if r.status == "done"]
        skipped = [r.name for r in self.records if r.status == "skipped"]
        rep = self.manifest["stages"].get("report", {})
        facts = rep.get("facts", {})
        verdict = ""
        if "margins_ok" in facts:
            verdict = "; margins " + ("hold" if facts["margins_ok"] else
                                      "FAILED: " + ", ".join(facts.get("failed", [])))
        html = self.outdir / "report.html"
        return (f"wncs run: {len(ran)} stage(s) ran ({', '.join(ran) or 'none'}), "
                f"{len(skipped)} unchanged ({', '.join(skipped) or 'none'}) in "
                f"{self.wall_s:.1f} s{verdict}; report: {html}")


# ----------------------------------------------------------------------------- hashing
_code_cache: dict[str, str] = {}


def clear_code_cache() -> None:
    """Forget the per-process cache of :func:`code_hash` (after the source changed on disk)."""
    _code_cache.clear()


def code_hash(modules: tuple[str, ...]) -> str:
    """SHA-256 over the source files of ``modules`` (packages: every .py below them)."""
    h = hashlib.sha256()
    for mod in modules:
        if mod not in _code_cache:
            spec = importlib.util.find_spec(mod)
            files: list[Path] = []
            if spec is not None and spec.submodule_search_locations:
                for loc in spec.submodule_search_locations:
                    files += sorted(Path(loc).rglob("*.py"))
            elif spec is not None and spec.origin:
                files = [Path(spec.origin)]
            hm = hashlib.sha256()
            for f in files:
                hm.update(f.name.encode())
                hm.update(f.read_bytes())
            _code_cache[mod] = hm.hexdigest()
        h.update(mod.encode())
        h.update(_code_cache[mod].encode())
    return h.hexdigest()


def _now() -> str:
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")


# ----------------------------------------------------------------------------- the pipeline
class Pipeline:
    """One ``wncs run`` in ``outdir`` for ``spec_path`` (None: the packaged default spec)."""

    def __init__(self, spec_path: str | os.PathLike | None, outdir: str | os.PathLike,
                 options: Options | None = None, force: tuple[str, ...] = (),
                 only: str | None = None, echo: Callable[[str], None] | None = None) -> None:
        from ..spec.loader import default_spec_path, load_spec

        self.spec_path = Path(spec_path) if spec_path is not None else default_spec_path()
        self.spec = load_spec(self.spec_path)
        self.outdir = Path(outdir)
        self.opts = options or Options()
        bad = [s for s in force if s not in STAGES and s != "all"]
        if bad:
            raise InputError(f"--force: unknown stage {bad[0]!r}; expected one of "
                             f"{', '.join(STAGES)} or 'all'")
        if only is not None and only not in STAGES:
            raise InputError(f"--only: unknown stage {only!r}; expected one of {', '.join(STAGES)}")
        self.force = set(STAGES) if "all" in force else set(force)
        self.only = only
        self.echo = echo or (lambda _msg: None)
        self.manifest_path = self.outdir / "manifest.json"
        self.manifest = self._load_manifest()
        self.records: list[StageRecord] = []

    # -- manifest
    def _load_manifest(self) -> dict:
        if self.manifest_path.is_file():
            try:
                m = json.loads(self.manifest_path.read_text())
                if isinstance(m, dict) and m.get("schema") == SCHEMA and isinstance(
                        m.get("stages"), dict):
                    return m
            except (OSError, ValueError):
                pass
            self.echo(f"note: ignoring unreadable {self.manifest_path}; every stage reruns")
        return {"schema": SCHEMA, "stages": {}}

    def _save(self) -> None:
        from .. import __version__

        self.manifest.update(schema=SCHEMA, spec=str(self.spec_path),
                             spec_sha256=self.spec.sha256, tool_version=__version__,
                             updated_utc=_now())
        write_text(self.manifest_path, json.dumps(self.manifest, indent=2, sort_keys=True,
                                                  default=str) + "\n")

    def path(self, name: str) -> Path:
        return self.outdir / name

    # -- inputs of each stage
    def _inputs(self, st: _stages.Stage) -> dict[str, str]:
        """SHA-256 of what ``st`` reads: its spec sections and the files its record names."""
        spec = self.spec if st.name == "identify" else self.design_spec
        out = {f"spec.{n}": sha256_obj(spec.raw.get(n)) for n in st.sections}
        files: dict[str, Any] = {}
        for key, src in st.inputs.items():
            if src == "spec":
                files[key] = self.spec_path
            elif src == "design_spec":
                files[key] = Path(spec.path)
            elif src == "logs":
                files |= {f"{key}{i}": p for i, p in enumerate(spec.logs)}
            elif src == "traces":
                files |= self._network_files(spec, key)
            elif src.startswith("option:"):
                files[key] = getattr(self.opts, src.split(":", 1)[1])
            elif src.endswith("?"):
                name = src[:-1]
                made = any(name in t.outputs and r.name == t.name and r.status in ("done", "skipped")
                           for t in _stages.STAGES for r in self.records)
                files[key] = self.path(name) if made and self.path(name).is_file() else None
            else:
                files[key] = self.path(src)
        for k, p in files.items():
            if p is None:
                continue
            if not Path(p).is_file():
                raise DataError("missing input of the pipeline (expected a file)", file=str(p))
            out[f"file.{k}"] = sha256_file(p)
        return out

    def _options(self, st: _stages.Stage) -> dict[str, Any]:
        """The options ``st``'s result depends on, defaults applied (hashed into its inputs)."""
        return {k: self.opts.get(k, st.name) for k in st.options}

    def _why_run(self, stage: str, inputs: dict[str, str]) -> str | None:
        """None when the stage is up to date, else why it must run."""
        rec = self.manifest["stages"].get(stage)
        if stage in self.force:
            return "forced"
        if not rec or rec.get("status") != "done":
            return "not run before" if not rec else f"last status {rec.get('status')}"
        old = rec.get("inputs") or {}
        changed = sorted(k for k in set(old) | set(inputs) if old.get(k) != inputs.get(k))
        if changed:
            return "changed: " + ", ".join(changed)
        for name, sha in (rec.get("outputs") or {}).items():
            p = self.path(name)
            if not p.is_file():
                return f"output {name} missing"
            if sha256_file(p) != sha:
                return f"output {name} modified"
        return None

    def _run_stage(self, st: _stages.Stage) -> bool:
        """Run (or skip) one stage; True when its outputs are available."""
        stage = st.name
        i = STAGES.index(stage) + 1
        inputs = self._inputs(st)
        inputs["code"] = code_hash(st.code)
        inputs["options"] = sha256_obj(self._options(st))
        why = self._why_run(stage, inputs)
        if why is None:
            self.records.append(StageRecord(stage, "skipped"))
            self.echo(f"[{i}/{len(STAGES)}] {stage}: unchanged, skipped")
            return True
        self.echo(f"[{i}/{len(STAGES)}] {stage} ({why}) ...")
        t0 = time.perf_counter()
        rec: dict[str, Any] = {"inputs": inputs, "started_utc": _now(), "status": "running",
                               "reason": why}
        self.manifest["stages"][stage] = rec
        try:
            facts = getattr(self, "_" + stage)() or {}
        except (WncsError, KeyboardInterrupt) as e:
            rec.update(status="failed", wall_s=round(time.perf_counter() - t0, 3),
                       message=str(e) or type(e).__name__)
            self.records.append(StageRecord(stage, "failed", rec["wall_s"], rec["message"]))
            self._save()
            self.echo(f"[{i}/{len(STAGES)}] {stage}: FAILED: {rec['message']}")
            raise
        wall = time.perf_counter() - t0
        rec.update(status="done", wall_s=round(wall, 3), facts=facts,
                   outputs={o: sha256_file(self.path(o)) for o in st.outputs
                            if o not in st.optional or self.path(o).is_file()})
        self.records.append(StageRecord(stage, "done", wall))
        self._save()
        self.echo(f"[{i}/{len(STAGES)}] {stage}: done in {wall:.1f} s")
        return True

    def _mark(self, stage: str, status: str, message: str = "") -> None:
        self.records.append(StageRecord(stage, status, 0.0, message))
        prev = self.manifest["stages"].get(stage)
        if status == "not needed":
            self.manifest["stages"][stage] = {"status": status, "message": message}
        elif prev is None:
            self.manifest["stages"][stage] = {"status": status, "message": message}

    # -- the stages
    def run(self) -> PipelineResult:
        t0 = time.perf_counter()
        make_folder(self.outdir)
        spec = self.spec
        _stages.validate_spec(spec)  # simulation and network sections: fail before any stage
        order = list(STAGES)
        last = order.index(self.only) if self.only else len(order) - 1

        def want(stage: str) -> bool:
            if order.index(stage) > last:
                self._mark(stage, "not run", f"--only {self.only}")
                return False
            return True

        self.design_spec = spec
        for st in _stages.STAGES:
            if not want(st.name):
                continue
            if st.needs and not getattr(spec, st.needs[0]):
                self._mark(st.name, "not needed", st.needs[1])
                self.echo(f"[{STAGES.index(st.name) + 1}/{len(STAGES)}] {st.name}: not needed "
                          f"({st.needs[1]})")
                continue
            self._run_stage(st)
            if st.name == "identify":
                from ..spec.loader import load_spec

                spec = self.design_spec = load_spec(self.path("spec_identified.yaml"))
        self._save()
        return PipelineResult(self.outdir, self.manifest, self.records,
                              time.perf_counter() - t0)

    def _network_files(self, spec: Any, key: str) -> dict[str, Path]:
        """Trace files the network section names (they feed the generated trace)."""
        out = {}
        for i, nd in enumerate(spec.network.nodes if spec.network is not None else ()):
            tr = nd.get("trace") if isinstance(nd, dict) else None
            if isinstance(tr, dict) and isinstance(tr.get("file"), str):
                p = spec.resolve(tr["file"])
                if p.is_file():
                    out[f"{key}{i}"] = p
        return out

    # each stage returns facts for the manifest
    def _identify(self) -> dict:
        from ..identify.spec_io import identify_spec, read_spec_logs, write_identified_spec

        logs = read_spec_logs(self.spec, [])
        res = identify_spec(self.spec, logs)
        write_identified_spec(self.spec, res, logs, self.path("spec_identified.yaml"))
        s = res.summary()
        return {k: s[k] for k in ("a1", "a2", "b1", "L", "nrmse_percent") if k in s}

    def _synth(self) -> dict:
        from ..formats.gainfile import provenance, read_gains, write_gains

        spec = self.design_spec
        if self.opts.gains:
            gs = read_gains(self.opts.gains)
            prov = dict(gs.provenance or {})
            prov["pipeline_synth"] = provenance(spec, command="wncs run", stage="synth",
                                                gains_from=str(self.opts.gains))
            gs = gs.replace(provenance=prov)
            write_gains(self.path("gains_lmi.h5"), gs)
            return {"source": str(self.opts.gains), "d_M": gs.d_M,
                    "certified_claim": bool((gs.certificate or {}).get("certified", False))}
        gs = _stages.synthesize(spec, solvers=self.opts.solvers, command="wncs run",
                                progress=self.echo if self.opts.progress is not False else None)
        write_gains(self.path("gains_lmi.h5"), gs)
        cert = gs.certificate or {}
        return {"d_M": gs.d_M, "certified": bool(cert.get("certified", False)),
                "criterion": cert.get("criterion"), "margin": cert.get("margin"),
                "solver": cert.get("solver")}

    def _tune(self) -> dict:
        from ..formats.gainfile import read_gains, write_gains

        src = self.path("gains_lmi.h5")
        gs, res = _stages.tune(read_gains(src), self.design_spec, source=str(src),
                               command="wncs run", stage="tune")
        write_gains(self.path("gains_tuned.h5"), gs)
        if not res.stable:
            self.echo(f"warning: no G in {list(res.bracket)} makes Phi({res.d}) Schur "
                      f"(best rho = {res.rho:.6f})")
        return {"G": res.G.ravel().tolist(), "rho": res.rho, "d": res.d, "stable": res.stable,
                "at_bound": res.at_bound, "G_previous": None if res.G_ref is None else
                res.G_ref.ravel().tolist(), "rho_previous": res.rho_ref}

    def _kalman(self) -> dict:
        from ..formats.gainfile import read_gains, write_gains

        gs, change = _stages.kalman(read_gains(self.path("gains_tuned.h5")), self.design_spec,
                                    command="wncs run", stage="kalman",
                                    solvers=self.opts.solvers,
                                    progress=self.echo if self.opts.progress is not False else None)
        write_gains(self.path("gains.h5"), gs)
        out: dict = {"K_max_abs_change": change}
        joint = (gs.provenance.get("kalman") or {}).get("law_t_joint")
        if joint:           # deployment.tune: joint moved F0 and G: (14) was re-certified
            out |= {"law_t_joint": joint, "d_M": gs.d_M, "d_M_before_retune":
                    (gs.certificate.get("before_retune") or {}).get("d_M")}
        return out

    def _analyze(self) -> dict:
        from ..analysis.sweep import write_sweep
        from ..formats.gainfile import read_gains

        gp = self.path("gains.h5")
        delays = self.opts.get("delays", "analyze")
        sw = _stages.analyze(read_gains(gp), str(gp), delays=delays,
                             horizons=self.opts.get("horizons", "analyze"),
                             scheduler=self.opts.scheduler, workers=self.opts.workers,
                             progress=self.opts.progress, command="wncs run", stage="analyze")
        write_sweep(self.path("sweep.h5"), sw)
        return {"max_stable_d_phi": sw.max_stable_d_phi,
                "max_stable_d_pred": sw.max_stable_d_pred, "delays": delays,
                "horizons": sw.provenance["horizons"]}

    def _predictor(self) -> dict:
        from ..formats.gainfile import read_gains
        from ..sim.setup import setup_from_spec
        from .predictor import choose_predictor

        spec = self.design_spec
        sim = dict(spec.simulation or {})
        seed = self.opts.seed if self.opts.seed is not None else sim.get("seed",
                                                                         _stages.DEFAULT_SEED)
        res = choose_predictor(spec, read_gains(self.path("gains.h5")), self.path("predictor.h5"),
                               setup=setup_from_spec(spec),
                               forced=self.opts.predictors or sim.get("predictors"),
                               sim_seed=int(seed), workers=self.opts.workers,
                               scheduler=self.opts.scheduler, progress=self.opts.progress,
                               log=self.echo)
        if res["use"] == str(self.path("predictor.h5")):
            res["use"] = "predictor.h5"    # relative to OUTDIR: the folder may move
        write_text(self.path("predictor.json"), json.dumps(jsonable(res), indent=2) + "\n")
        return {"mode": res["mode"], "use": res["use"], "winners": res["winners"]}

    def _simulate(self) -> dict:
        from ..formats.gainfile import read_gains
        from ..formats.run import write_run
        from ..network.generate import generate
        from ..network.traces import write_trace
        from ..sim.setup import setup_from_spec
        from ..sim.simulate import simulate

        spec = self.design_spec
        sim = dict(spec.simulation or {})
        gp = self.path("gains.h5")
        gs = read_gains(gp)
        duration = float(self.opts.duration_s
                         or sim.get("duration", _stages.DEFAULT_SIM_DURATION_S))
        seed = self.opts.seed if self.opts.seed is not None else None
        trace = generate(spec, duration, h=gs.h, seed=seed)
        write_trace(self.path("trace.h5"), trace)
        ctrls = tuple(self.opts.controllers or sim.get("controllers", _stages.DEFAULT_CONTROLLERS))
        setup = setup_from_spec(spec)
        kind = json.loads(self.path("predictor.json").read_text())["use"]  # the predictor stage's
        if kind == "predictor.h5":
            kind = str(self.path("predictor.h5"))
        mon = getattr(spec, "monitor", None) or {"action": "alarm", "law": None}
        dep = getattr(spec, "deployment", None) or {"law": "A", "t_lags": None}
        if dep["law"] not in ctrls:          # the deployed law is always simulated
            ctrls = (*ctrls, dep["law"])
        lags = dep.get("t_lags") or (None, None)
        res = simulate(str(gp), str(self.path("trace.h5")), ctrls, duration_s=duration,
                       seed=int(sim.get("seed", _stages.DEFAULT_SEED) if seed is None else seed),
                       predictors=kind,
                       controller_options={"monitor": mon["action"], "monitor_law": mon["law"],
                                           "lag_actuator": lags[0], "lag_sensor": lags[1]},
                       setup=setup)
        write_run(self.path("run.h5"), res)
        return {"duration_s": duration, "predictors": kind, "controllers": list(ctrls),
                "summary": {k: {kk: vv for kk, vv in v.items()
                                if kk in ("stable", "diverged_at_s") or kk.startswith("rms_tracking")}
                            for k, v in res.summary().items()}}

    def _report(self) -> dict:
        from ..analysis.check import run_check, write_junit
        from ..report import make_report

        spec = self.design_spec
        gp = self.path("gains.h5")
        run = self.path("run.h5") if any(r.name == "simulate" and r.status in ("done", "skipped")
                                         for r in self.records) else None
        from .._util.threads import single_blas_thread

        with single_blas_thread():  # the margins' many small eigenproblems (_util.threads)
            chk = run_check(gp, baseline=self.opts.baseline, requirements=spec.requirements,
                            solvers=self.opts.solvers, reuse=True,
                            deployed_law=spec.deployment["law"])
        write_text(self.path("check.json"), json.dumps(jsonable(chk.as_dict()), indent=2) + "\n")
        write_junit(self.path("check.xml"), chk)
        pj = self.path("predictor.json")
        pred = json.loads(pj.read_text()) if run and pj.is_file() else None
        res = make_report(gp, self.path("sweep.h5"), [run] if run else [],
                          out=self.path("report"), spec=spec, check=chk, predictor=pred)
        return {"margins_ok": res.ok, "failed": [i.name for i in chk.failed],
                "figures": res.figures, "sections": res.sections}


def run_pipeline(spec_path: str | os.PathLike | None, outdir: str | os.PathLike, *,
                 options: Options | None = None, force: tuple[str, ...] = (),
                 only: str | None = None, echo: Callable[[str], None] | None = None
                 ) -> PipelineResult:
    """Run the whole pipeline (``wncs run``), from a spec to the margin report.

    Stages: identify, synth, tune, kalman, analyze, simulate, report; each is skipped when its
    inputs are unchanged.

    Parameters
    ----------
    spec_path : str or PathLike, optional
        The system spec (None: the packaged default spec).
    outdir : str or PathLike
        Output folder: each stage's file, the manifest and the report.
    options : Options, optional
        Stage options (None: the spec's values and the defaults).
    force : tuple of str
        Stages rerun even when their inputs are unchanged.
    only : str, optional
        Run this stage only (its inputs must exist).
    echo : callable, optional
        Called with one line of progress text per stage.

    Returns
    -------
    PipelineResult
        The output folder, the manifest and one record per stage (status, wall time).
    """
    return Pipeline(spec_path, outdir, options, force, only, echo).run()
