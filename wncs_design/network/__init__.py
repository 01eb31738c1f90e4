"""Network: RTT traces, Markov-modulated WiFi delay models, fitting, statistics, the UDP RTT
measurement of Section II-A, and a trace-driven UDP delay relay.

Modules: ``traces`` (Trace, read/write, eq. (2)-(3) delays in samples), ``models`` (presets,
``generate``, ``episode_trace``), ``netspec`` (network section of a spec), ``fit``, ``stats``,
``packets`` (wire format), ``measure`` (leader/follower), ``relay``, ``netem``.
"""

from .generate import generate
from .models import DEFAULT_PRESET, PRESETS, SEVERITY, GEParams, episode_trace, preset
from .netspec import Network, Node, load_network, preset_network
from .traces import (
    Trace,
    quantize,
    read_rtt_sequence,
    read_trace,
    resample_rtt_sequence,
    resample_trace,
    sequence_as_packets,
    to_samples,
    write_trace,
)

__all__ = [
    "DEFAULT_PRESET",
    "PRESETS",
    "SEVERITY",
    "GEParams",
    "Network",
    "Node",
    "Trace",
    "episode_trace",
    "generate",
    "load_network",
    "preset",
    "preset_network",
    "sequence_as_packets",
    "quantize",
    "read_rtt_sequence",
    "read_trace",
    "resample_rtt_sequence",
    "resample_trace",
    "to_samples",
    "write_trace",
]
