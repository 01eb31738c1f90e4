"""Writes tests/data/wifi_like_rtt_sequence.csv: a SYNTHETIC stand-in for the real WiFi trace of
../shared/data (whose README asks that it not be copied into the repository), in the same format
(one round trip in ms per line, in measurement order) and of the same character: a lognormal
normal state near 4.6 ms, spikes of tens of ms, and two of seconds. Deterministic (seed 20261217).

    python tests/data/make_wifi_like.py
"""

from pathlib import Path

import numpy as np

rng = np.random.default_rng(20261217)
n = 2000
x = np.exp(rng.normal(np.log(4.6), 0.25, n))            # the normal state [ms]
spikes = rng.random(n) < 0.03                             # isolated spikes of tens of ms
x[spikes] = np.exp(rng.normal(np.log(35.0), 0.35, spikes.sum()))
x[[400, 1500]] = [1200.0, 2600.0]                          # two stalls of seconds
x[0] = 120.0                                               # the first round trip is slow too
out = Path(__file__).with_name("wifi_like_rtt_sequence.csv")
out.write_text("".join(f"{v:.5g}\n" for v in x))
print(f"wrote {out} ({n} round trips, median {np.median(x):.2f} ms)")
