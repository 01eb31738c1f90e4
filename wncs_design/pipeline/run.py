"""``wncs run``: the whole pipeline, from a spec to the margin report, with a manifest.

Stages, in order (each calls the library function that owns it):

============  ===================================================  ==========================
stage         does                                                 writes (in OUTDIR)
============  ===================================================  ==========================
identify      fit (31) from the spec's ``logs`` (only when named)   spec_identified.yaml
synth         delay-robust F0 by LMIs, certified d_M, F1, H0, G, K  gains_lmi.h5
tune          G minimizing rho(Phi(d_M)) of (15)                    gains_tuned.h5
kalman        steady-state Kalman gain K of (16) from the spec      gains.h5 (final)
analyze       (d, H) sweep of rho(Phi) (15) and rho(Phi') (41)      sweep.h5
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

from .._util.atomic import write_text
from .._util.hashing import sha256_file, sha256_obj
from .._util.jsonio import jsonable
from ..errors import DataError, InputError, WncsError

SCHEMA = "wncs-pipeline/1"
STAGES = ("identify", "synth", "tune", "kalman", "analyze", "simulate", "report")

#: library modules whose source each stage's result depends on (a change reruns the stage)
CODE = {
    "identify": ("wncs_design.identify", "wncs_design.formats.iolog", "wncs_design.spec.loader"),
    "synth": ("wncs_design.lmi", "wncs_design.design", "wncs_design.lti.servo", "wncs_design.lti.kalman",
              "wncs_design.spec.loader", "wncs_design.lti.plant", "wncs_design.formats.gainfile"),
    "tune": ("wncs_design.design.tune", "wncs_design.lti.spectra"),
    "kalman": ("wncs_design.lti.kalman",),
    "analyze": ("wncs_design.analysis.sweep", "wncs_design.lti.spectra"),
    "simulate": ("wncs_design.sim.simulate", "wncs_design.runtime", "wncs_design.network",
                 "wncs_design.rtt"),
    "report": ("wncs_design.report", "wncs_design.analysis.check", "wncs_design.lmi",
               "wncs_design.lti.spectra"),
}


@dataclass
class Options:
    """Options of ``wncs run`` (None: the spec's value or the default)."""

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

    def stage_options(self, stage: str) -> dict[str, Any]:
        """The options a stage's result depends on (hashed into its inputs)."""
        pick = {
            "identify": (),
            "synth": ("gains", "solvers"),
            "tune": (),
            "kalman": (),
            "analyze": ("delays", "horizons"),
            "simulate": ("duration_s", "controllers", "predictors", "seed"),
            "report": ("baseline", "solvers"),
        }[stage]
        return {k: getattr(self, k) for k in pick}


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
        self.echo = echo or (lambda s: None)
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
    def _section(self, spec: Any, *names: str) -> dict[str, str]:
        return {f"spec.{n}": sha256_obj(spec.raw.get(n)) for n in names}

    def _files(self, **files: str | os.PathLike | None) -> dict[str, str]:
        out = {}
        for k, p in files.items():
            if p is None:
                continue
            if not Path(p).is_file():
                raise DataError("missing input of the pipeline (expected a file)", file=str(p))
            out[f"file.{k}"] = sha256_file(p)
        return out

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

    def _run_stage(self, stage: str, inputs: dict[str, str], fn: Callable[[], dict],
                   outputs: list[str]) -> bool:
        """Run (or skip) one stage; True when its outputs are available."""
        i = STAGES.index(stage) + 1
        inputs = dict(inputs)
        inputs["code"] = code_hash(CODE[stage])
        inputs["options"] = sha256_obj(self.opts.stage_options(stage))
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
            facts = fn() or {}
        except (WncsError, KeyboardInterrupt) as e:
            rec.update(status="failed", wall_s=round(time.perf_counter() - t0, 3),
                       message=str(e) or type(e).__name__)
            self.records.append(StageRecord(stage, "failed", rec["wall_s"], rec["message"]))
            self._save()
            self.echo(f"[{i}/{len(STAGES)}] {stage}: FAILED: {rec['message']}")
            raise
        wall = time.perf_counter() - t0
        rec.update(status="done", wall_s=round(wall, 3), facts=facts,
                   outputs={o: sha256_file(self.path(o)) for o in outputs})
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
        self.outdir.mkdir(parents=True, exist_ok=True)
        spec = self.spec
        order = list(STAGES)
        last = order.index(self.only) if self.only else len(order) - 1

        def want(stage: str) -> bool:
            if order.index(stage) > last:
                self._mark(stage, "not run", f"--only {self.only}")
                return False
            return True

        # identify
        if not spec.logs:
            self._mark("identify", "not needed", "the spec names no logs")
        elif want("identify"):
            self._run_stage("identify", self._section(spec, "plant") | self._files(
                spec=self.spec_path, **{f"log{i}": p for i, p in enumerate(spec.logs)}),
                self._identify, ["spec_identified.yaml"])
            from ..spec.loader import load_spec

            spec = load_spec(self.path("spec_identified.yaml"))
        self.design_spec = spec
        if want("synth"):
            ins = self._section(spec, "plant", "design")
            if self.opts.gains:
                ins |= self._files(gains=self.opts.gains)
            self._run_stage("synth", ins, self._synth, ["gains_lmi.h5"])
        if want("tune"):
            self._run_stage("tune", self._section(spec, "design") | self._files(
                gains=self.path("gains_lmi.h5")), self._tune, ["gains_tuned.h5"])
        if want("kalman"):
            self._run_stage("kalman", self._section(spec, "plant", "design") | self._files(
                gains=self.path("gains_tuned.h5")), self._kalman, ["gains.h5"])
        if want("analyze"):
            self._run_stage("analyze", self._files(gains=self.path("gains.h5")), self._analyze,
                            ["sweep.h5"])
        if want("simulate"):
            if spec.network is None:
                self._mark("simulate", "not needed", "the spec has no network section")
            else:
                self._run_stage("simulate", self._section(spec, "network", "simulation", "monitor")
                                | self._network_files(spec)
                                | self._files(gains=self.path("gains.h5")),
                                self._simulate, ["trace.h5", "run.h5"])
        if want("report"):
            run = self.path("run.h5") if self.path("run.h5").is_file() and any(
                r.name == "simulate" and r.status in ("done", "skipped")
                for r in self.records) else None
            self._run_stage("report", self._section(spec, "requirements", "name")
                            | self._files(gains=self.path("gains.h5"),
                                          sweep=self.path("sweep.h5"), run=run,
                                          baseline=self.opts.baseline,
                                          spec=self._spec_file(spec)),
                            lambda: self._report(run), ["check.json", "check.xml",
                                                        "report.html", "report.pdf"])
        self._save()
        return PipelineResult(self.outdir, self.manifest, self.records,
                              time.perf_counter() - t0)

    def _spec_file(self, spec: Any) -> Path:
        return Path(spec.path)

    def _network_files(self, spec: Any) -> dict[str, str]:
        """Hashes of trace files the network section names (they feed the generated trace)."""
        out = {}
        for i, nd in enumerate(spec.network.nodes):
            tr = nd.get("trace") if isinstance(nd, dict) else None
            if isinstance(tr, dict) and isinstance(tr.get("file"), str):
                p = spec.resolve(tr["file"])
                if p.is_file():
                    out[f"file.trace{i}"] = sha256_file(p)
        return out

    # each stage returns facts for the manifest
    def _identify(self) -> dict:
        from ..identify.fit import identify_spec, read_spec_logs, write_identified_spec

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
        gs = synthesize(spec, solvers=self.opts.solvers, progress=self.opts.progress,
                        echo=self.echo)
        write_gains(self.path("gains_lmi.h5"), gs)
        cert = gs.certificate or {}
        return {"d_M": gs.d_M, "certified": bool(cert.get("certified", False)),
                "criterion": cert.get("criterion"), "margin": cert.get("margin")}

    def _tune(self) -> dict:
        from ..design.tune import tune_g
        from ..formats.gainfile import provenance, read_gains, write_gains

        spec = self.design_spec
        src = self.path("gains_lmi.h5")
        gs = read_gains(src)
        res = tune_g(gs.Ad, gs.Bd, gs.F0, gs.F1, gs.d_M, bracket=tuple(spec.design.G_bracket),
                     G0=gs.G)
        prov = dict(gs.provenance or {})
        prov["tune_g"] = provenance(spec, command="wncs run", stage="tune", source=str(src),
                                    d=int(gs.d_M))
        write_gains(self.path("gains_tuned.h5"),
                    gs.replace(G=res.G, tuning=res.as_tuning() | {"source": str(src)},
                               provenance=prov))
        if not res.stable:
            self.echo(f"warning: no G in {spec.design.G_bracket} makes Phi({gs.d_M}) Schur "
                      f"(best rho = {res.rho:.6f})")
        return {"G": res.G.ravel().tolist(), "rho": res.rho, "d": res.d, "stable": res.stable,
                "at_bound": res.at_bound, "G_previous": None if res.G_ref is None else
                res.G_ref.ravel().tolist(), "rho_previous": res.rho_ref}

    def _kalman(self) -> dict:
        import numpy as np

        from ..formats.gainfile import provenance, read_gains, write_gains
        from ..lti.kalman import steady_state_kalman

        spec = self.design_spec
        gs = read_gains(self.path("gains_tuned.h5"))
        K = steady_state_kalman(gs.Ad, gs.Bd, gs.C, spec.design.kalman_W, spec.design.kalman_V)
        prov = dict(gs.provenance or {})
        prov["kalman"] = provenance(spec, command="wncs run", stage="kalman",
                                    equation="(16), steady state")
        change = float(np.max(np.abs(K - gs.K))) if gs.K.shape == K.shape else float("nan")
        write_gains(self.path("gains.h5"), gs.replace(K=K, provenance=prov))
        return {"K_max_abs_change": change}

    def _analyze(self) -> dict:
        from ..analysis.sweep import parse_span, run_sweep, write_sweep
        from ..formats.gainfile import provenance, read_gains

        gp = self.path("gains.h5")
        gs = read_gains(gp)
        delays = self.opts.delays or "0:60"
        d = parse_span(delays, "--delays")
        horizons = self.opts.horizons or f"0:{int(d.max())}"
        H = parse_span(horizons, "--horizons")
        sw = run_sweep(gs.Ad, gs.Bd, gs.F0, gs.F1, gs.G, d, H, scheduler=self.opts.scheduler,
                       workers=self.opts.workers, progress=self.opts.progress)
        sha = sha256_file(gp)
        sw.gains = {"Ad": gs.Ad, "Bd": gs.Bd, "F0": gs.F0, "F1": gs.F1, "G": gs.G, "H0": gs.H0,
                    "h": float(gs.h), "L": int(gs.L), "d_m": int(gs.d_m), "d_M": int(gs.d_M)}
        sw.attrs = {"gains_file": str(gp), "gains_sha256": sha}
        sw.provenance = provenance(None, command="wncs run", stage="analyze",
                                   gains_file=str(gp), gains_sha256=sha, delays=delays,
                                   horizons=horizons, method=sw.method,
                                   scheduler=self.opts.scheduler or "local",
                                   gains=dict(gs.provenance or {}))
        write_sweep(self.path("sweep.h5"), sw)
        return {"max_stable_d_phi": sw.max_stable_d_phi,
                "max_stable_d_pred": sw.max_stable_d_pred, "delays": delays,
                "horizons": horizons}

    def _simulate(self) -> dict:
        from ..network.generate import generate
        from ..network.traces import write_trace
        from ..sim.simulate import default_predictor_kind, simulate, write_run

        spec = self.design_spec
        sim = dict(spec.simulation or {})
        gp = self.path("gains.h5")
        from ..formats.gainfile import read_gains

        gs = read_gains(gp)
        duration = float(self.opts.duration_s or sim.get("duration", 60.0))
        seed = self.opts.seed if self.opts.seed is not None else None
        trace = generate(spec, duration, h=gs.h, seed=seed)
        write_trace(self.path("trace.h5"), trace)
        ctrls = tuple(self.opts.controllers or sim.get("controllers", ("A", "B", "C")))
        kind = self.opts.predictors or sim.get("predictors") or default_predictor_kind()
        mon = getattr(spec, "monitor", None) or {"action": "alarm", "law": None}
        res = simulate(str(gp), str(self.path("trace.h5")), ctrls, duration_s=duration,
                       seed=int(sim.get("seed", 0) if seed is None else seed), predictors=kind,
                       controller_options={"monitor": mon["action"], "monitor_law": mon["law"]})
        write_run(self.path("run.h5"), res)
        return {"duration_s": duration, "predictors": kind, "controllers": list(ctrls),
                "summary": {k: {kk: v[kk] for kk in ("stable", "diverged_at_s",
                                                     "rms_tracking_deg")}
                            for k, v in res.summary().items()}}

    def _report(self, run: Path | None) -> dict:
        from ..analysis.check import run_check, write_junit
        from ..report import make_report

        spec = self.design_spec
        gp = self.path("gains.h5")
        chk = run_check(gp, baseline=self.opts.baseline, requirements=spec.requirements,
                        solvers=self.opts.solvers)
        write_text(self.path("check.json"), json.dumps(jsonable(chk.as_dict()), indent=2) + "\n")
        write_junit(self.path("check.xml"), chk)
        res = make_report(gp, self.path("sweep.h5"), [run] if run else [],
                          out=self.path("report"), spec=spec, check=chk)
        return {"margins_ok": res.ok, "failed": [i.name for i in chk.failed],
                "figures": res.figures, "sections": res.sections}


def synthesize(spec: Any, solvers: tuple[str, ...] | None = None,
               progress: bool | None = None, echo: Callable[[str], None] | None = None):
    """What ``wncs synth-lmi SPEC`` computes (wncs_design.design.synthesis.synthesize_gainset):
    F0 maximizing the certified d_M, its numpy-verified certificate, and F1, H0, G, K."""
    from ..design import synthesis

    return synthesis.synthesize_gainset(spec, progress=echo if progress is not False else None,
                                        command="wncs run")


def run_pipeline(spec_path: str | os.PathLike | None, outdir: str | os.PathLike, *,
                 options: Options | None = None, force: tuple[str, ...] = (),
                 only: str | None = None, echo: Callable[[str], None] | None = None
                 ) -> PipelineResult:
    """Run ``wncs run``; see the module docstring."""
    return Pipeline(spec_path, outdir, options, force, only, echo).run()
