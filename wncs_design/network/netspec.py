"""The network section of a spec (or a standalone network YAML), validated down to model
parameters and trace files.

Shape (the section's keys are checked by :func:`wncs_design.spec.loader.parse_network`)::

    network:
      nodes:
        - name: sensor1                       # controller <-> Sensor1 (theta): RTT1
          model: {preset: wifi-5ghz, params: {spike_prob: 0.02}}
        - name: sensor2                       # controller <-> Sensor2 (alpha): RTT2
          trace: {file: rtt.csv, column: rtt2}   # a trace file, or a one-RTT-per-line sequence
      correlated: true                        # correlated model nodes share one state path
      rtt1_doubled: true                      # Section V-D rule on the sensor1 column
      seed: 0

A standalone network YAML is the same mapping without the ``network:`` level. Trace paths are
relative to the YAML file.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import DataError, SpecError
from .models import DEFAULT_PRESET, PRESETS, GEParams, params_from_dict
from .traces import read_rtt_sequence, read_trace, resample_rtt_sequence, resample_trace


@dataclass
class Node:
    """One link: a model (``params``) or a recorded trace column (``trace_file``)."""

    name: str
    params: GEParams | None = None
    preset: str | None = None
    overrides: dict[str, float] = field(default_factory=dict)
    trace_file: Path | None = None
    column: str | None = None

    def describe(self) -> dict[str, Any]:
        if self.params is not None:
            return {"preset": self.preset, "params": self.params.to_dict()}
        return {"trace": {"file": str(self.trace_file), "column": self.column}}

    def trace_column(self, n: int, h: float) -> np.ndarray:
        """The node's recorded RTTs [ms] held onto the h clock, first ``n`` samples. (n,)."""
        assert self.trace_file is not None
        f = str(self.trace_file)
        if _is_sequence(self.trace_file):
            tr = resample_rtt_sequence(read_rtt_sequence(self.trace_file), h)
        else:
            tr = read_trace(self.trace_file)
            tr = resample_trace(tr, h)
        col = self.column or tr.names[0]
        if col not in tr.names:
            raise DataError(f"no column {col!r}; columns are {tr.names}", file=f,
                            field="column")
        x = tr.column(col)
        if x.size < n:
            raise DataError(f"trace covers {x.size * h:.3f} s on the h = {h} s clock; "
                            f"{n * h:.3f} s were asked for", file=f, field=col)
        return x[:n].copy()


@dataclass
class Network:
    """A validated network: nodes in order (node i gives trace column ``rtt{i+1}``)."""

    nodes: list[Node]
    correlated: bool = True
    rtt1_doubled: bool = True
    seed: int = 0
    h: float | None = None
    path: Path | None = None

    def sensor1_index(self) -> int:
        """Column doubled by the Section V-D rule: node ``sensor1``, else the first node."""
        for i, nd in enumerate(self.nodes):
            if nd.name == "sensor1":
                return i
        return 0



def _is_sequence(p: Path) -> bool:
    """True for a headerless one-RTT-per-line file (e.g. the shared WiFi RTT CSV)."""
    if p.suffix.lower() in (".h5", ".hdf5"):
        return False
    try:
        with open(p) as fh:
            for line in fh:
                s = line.strip()
                if not s or s.startswith("#"):
                    continue
                try:
                    float(s)
                    return True
                except ValueError:
                    return False
    except OSError as e:
        raise DataError(f"cannot read ({e.strerror})", file=str(p)) from None
    return False


def preset_network(name: str = DEFAULT_PRESET, nodes: int = 2, *, correlated: bool = True,
                   rtt1_doubled: bool = True, seed: int = 0) -> Network:
    """Nodes ``sensor1..sensorN`` all on preset ``name``."""
    if name not in PRESETS:
        raise SpecError(f"unknown preset {name!r}; expected one of {sorted(PRESETS)}",
                        field="model.preset")
    return Network([Node(f"sensor{i + 1}", PRESETS[name], name) for i in range(nodes)],
                   correlated, rtt1_doubled, seed)


def load_network(src: Any) -> Network:
    """Validate a network (the nodes' RTT models of Section II-A) from any of its sources.

    Parameters
    ----------
    src : Network, SystemSpec, NetworkSpec, dict, str or PathLike
        A Network (returned as is), a :class:`wncs_design.spec.loader.SystemSpec` or its
        :class:`wncs_design.spec.loader.NetworkSpec`, a dict (``{"network": ...}`` or the
        section), a YAML path (system spec or standalone network), or a preset name
        (``wifi-5ghz``, ...).

    Returns
    -------
    Network
        Nodes (a Markov-modulated model or a trace each), ``correlated``, ``rtt1_doubled``,
        ``seed``.

    Raises
    ------
    SpecError
        Naming file, line and field.
    """
    from ..spec import loader as S

    if isinstance(src, Network):
        return src
    if isinstance(src, S.SystemSpec):
        if src.network is None:
            raise src.error("network", "the spec has no network section")
        ctx = S._Ctx(str(src.path), src.lines)
        return _build(ctx, src.network, "network", src.path.parent, src.path)
    if isinstance(src, S.NetworkSpec):
        return _build(S._Ctx("<network>", {}), src, "network", Path.cwd(), None)
    if isinstance(src, dict):
        d = src.get("network", src) if "nodes" not in src else src
        ctx = S._Ctx("<network>", {})
        return _build(ctx, S.parse_network(ctx, d), "network", Path.cwd(), None)
    if isinstance(src, (str, os.PathLike)):
        p = Path(src)
        if not p.exists() and isinstance(src, str) and src in PRESETS:
            return preset_network(src)
        value, ctx, _ = S.read_yaml(p)
        if not isinstance(value, dict):
            raise SpecError("expected a mapping (a spec with 'network:' or a network with "
                            "'nodes:')", file=str(p))
        if "network" in value:
            if value["network"] is None:
                raise ctx.error("network", "the network section is empty")
            net = S.parse_network(ctx, value["network"], "network")
            return _build(ctx, net, "network", p.parent, p)
        if "nodes" in value:
            ctx = S._Ctx(str(p), {("network." + k if k else "network"): v
                                  for k, v in ctx.lines.items()})
            net = S.parse_network(ctx, value, "network")
            return _build(ctx, net, "network", p.parent, p)
        raise SpecError("expected a 'network:' section or a top-level 'nodes:' list",
                        file=str(p))
    raise SpecError(f"cannot read a network from {type(src).__name__}", field="network")


def _build(ctx: Any, net: Any, path: str, base: Path, file: Path | None) -> Network:
    nodes = []
    names = set()
    for i, nd in enumerate(net.nodes):
        pth = f"{path}.nodes[{i}]"
        name = nd["name"]
        if name in names:
            raise ctx.error(f"{pth}.name", f"duplicate node name {name!r}")
        names.add(name)
        if "model" in nd:
            m = nd["model"] or {}
            pre = m.get("preset", DEFAULT_PRESET)
            if pre not in PRESETS:
                raise ctx.error(f"{pth}.model.preset",
                                f"unknown preset {pre!r}; expected one of {sorted(PRESETS)}")
            over = m.get("params") or {}
            try:
                params = params_from_dict(over, PRESETS[pre], where=f"{pth}.model.params")
            except SpecError as e:
                raise ctx.error(e.field or pth, e.message.split(": ", 1)[-1]) from None
            nodes.append(Node(name, params, pre, dict(over)))
        else:
            tr = nd["trace"]
            f = Path(tr["file"])
            f = f if f.is_absolute() else base / f
            if not f.exists():
                raise ctx.error(f"{pth}.trace.file", f"no such trace file {str(f)!r}")
            col = tr.get("column")
            if col is not None and not isinstance(col, str):
                raise ctx.error(f"{pth}.trace.column", f"expected a column name, got {col!r}")
            nodes.append(Node(name, trace_file=f, column=col))
    h = None
    if isinstance(net.raw, dict) and net.raw.get("h") is not None:
        hv = net.raw["h"]
        if isinstance(hv, bool) or not isinstance(hv, (int, float)) or not hv > 0:
            raise ctx.error(f"{path}.h", f"expected a positive period in seconds, got {hv!r}")
        h = float(hv)
    return Network(nodes, bool(net.correlated), bool(net.rtt1_doubled), int(net.seed), h, file)
