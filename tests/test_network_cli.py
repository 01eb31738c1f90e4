"""`wncs net ...` and `wncs measure ...` end to end (in-process, plus one run of the three
real processes on 127.0.0.1)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from wncs_cli.main import main

from wncs_design.network.models import episode_trace
from wncs_design.network.traces import read_trace, write_trace

SPEC = Path(__file__).resolve().parents[1] / "specs" / "pendulum_manipulator.yaml"
WNCS = Path(sys.executable).parent / "wncs"


def _wncs(capsys, *args):
    with pytest.raises(SystemExit) as e:
        main([str(a) for a in args])
    out = capsys.readouterr()
    return e.value.code, out.out, out.err


def test_generate_stats_fit_netem(tmp_path, capsys):
    tr = tmp_path / "g.h5"
    code, out, _ = _wncs(capsys, "net", "generate", SPEC, "--duration", 60, "--seed", 4,
                         "-o", tr)
    assert code == 0 and json.loads(out)["samples"] == 12000
    t = read_trace(tr)
    assert t.names == ["rtt1", "rtt2"] and t.meta["seed"] == 4
    code, out, _ = _wncs(capsys, "net", "stats", tr, "--plot", tmp_path / "g.png")
    s = json.loads(out)
    assert code == 0 and (tmp_path / "g.png").stat().st_size > 10_000
    assert s["columns"]["rtt2"]["normal"]["mode_samples"] == 2
    fitted = tmp_path / "fit.yaml"
    code, out, _ = _wncs(capsys, "net", "fit", tr, "-o", fitted)
    assert code == 0 and "rtt_median_ms" in out
    # the fitted network is a valid NETSPEC again
    code, out, _ = _wncs(capsys, "net", "generate", fitted, "--duration", 5, "-o",
                         tmp_path / "g2.csv")
    assert code == 0 and read_trace(tmp_path / "g2.csv").n == 1000
    code, out, _ = _wncs(capsys, "net", "netem", SPEC, "--host", "sensor1=10.0.0.2")
    assert code == 0 and "netem delay 17.000ms" in out and "10.0.0.2/32" in out
    assert "loss gemodel" in out
    code, out, _ = _wncs(capsys, "net", "netem", SPEC, "--schedule", 0.3, "--seed", 1)
    assert code == 0 and out.count("sleep 0.1") == 3 and "loss random" in out


def test_episode_command(tmp_path, capsys):
    code, out, _ = _wncs(capsys, "net", "episode", "--severity", "severe", "--peak", 40,
                         "--seed", 1, "-o", tmp_path / "e.csv")
    res = json.loads(out)
    assert code == 0 and res["peak_samples"] == 40 and res["seen_max_samples"][1] == 40
    assert read_trace(tmp_path / "e.csv").n == 800
    code, _, err = _wncs(capsys, "net", "episode", "--severity", "x-y", "-o", tmp_path / "f.h5")
    assert code == 2 and "LO-HI" in err


def test_bad_inputs_are_one_line_errors(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("network:\n  nodes:\n    - name: sensor1\n      model: {preset: nope}\n")
    code, out, err = _wncs(capsys, "net", "generate", bad, "--duration", 1, "-o",
                           tmp_path / "x.h5")
    assert code == 2 and err.startswith(f"error: {bad}:4: network.nodes[0].model.preset")
    assert len(err.strip().splitlines()) == 1 and not (tmp_path / "x.h5").exists()
    csv = tmp_path / "bad.csv"
    csv.write_text("t,rtt1\n0,1\n0.005,-3\n")
    code, _, err = _wncs(capsys, "net", "stats", csv)
    assert code == 2 and f"{csv}:3: rtt1: negative RTT" in err
    code, _, err = _wncs(capsys, "measure", "leader", "--peer", "nohost", "--count", 1)
    assert code == 2 and "--peer: expected HOST:PORT" in err


def test_relay_command_from_netspec_stops_on_duration(capsys):
    code, out, err = _wncs(capsys, "net", "relay", "--listen", "127.0.0.1:0", "--upstream",
                           "127.0.0.1:9", "--netspec", SPEC, "--node", "sensor2",
                           "--model-duration", 5, "--duration", 0.3)
    assert code == 0 and json.loads(out)["forwarded"] == 0 and "relaying 127.0.0.1:" in err
    code, _, err = _wncs(capsys, "net", "relay", "--listen", "127.0.0.1:0", "--upstream",
                         "127.0.0.1:9", "--netspec", SPEC, "--node", "sensor9")
    assert code == 2 and "sensor9" in err
    code, _, err = _wncs(capsys, "net", "relay", "--listen", "127.0.0.1:0", "--upstream",
                         "127.0.0.1:9")
    assert code == 2 and "exactly one of --trace or --netspec" in err


def _start(args):
    p = subprocess.Popen([str(WNCS), *map(str, args)], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, env={**os.environ})
    line = p.stderr.readline()  # "... listening on HOST:PORT" / "relaying HOST:PORT -> ..."
    addr = line.split(" on ")[-1] if " on " in line else line.split()[1]
    return p, addr.strip()


@pytest.mark.network
@pytest.mark.skipif(not WNCS.exists(), reason=f"{WNCS} (console script) is not installed")
@pytest.mark.parametrize("keyed", [False, True])
def test_three_processes_on_loopback(tmp_path, monkeypatch, keyed):
    sched = episode_trace("mild", duration_s=2.0, start_s=0.3, episode_s=0.6, seed=3)
    write_trace(tmp_path / "sched.csv", sched)
    key = []
    if keyed:                    # the key travels in the environment, never on the command line
        monkeypatch.setenv("WNCS_TEST_NET_KEY", "a key of sixteen bytes or more")
        key = ["--key-env", "WNCS_TEST_NET_KEY"]
    fol, faddr = _start(["measure", "follower", "--listen", "127.0.0.1:0", "--idle", 2,
                         "--duration", 60, *key])
    rel, raddr = _start(["net", "relay", "--listen", "127.0.0.1:0", "--upstream", faddr,
                         "--trace", tmp_path / "sched.csv", "--column", "rtt2", "--index",
                         "count", "--idle", 2, "--duration", 60, *key])
    try:
        args = ["measure", "leader", "--peer", raddr, "--count", 300, "--bind", "127.0.0.1:0",
                "--drain", 0.5, "-o", tmp_path / "m.h5", *key]
        out = subprocess.run([str(WNCS), *map(str, args)], capture_output=True, text=True,
                             timeout=60)
        fo, _ = fol.communicate(timeout=30)
        ro, _ = rel.communicate(timeout=30)
    finally:
        for p in (fol, rel):
            if p.poll() is None:
                p.kill()
    assert out.returncode == 0, out.stderr
    res = json.loads(out.stdout)
    assert res["packets"] == 300 and res["lost"] == 0 and res["counters"]["malformed"] == 0
    assert json.loads(fo)["valid"] == 300 and json.loads(ro)["forwarded"] == 300
    if keyed:                    # sealed both ways, checked by all three, nothing dropped
        for c in (res["counters"]["auth"], json.loads(fo)["auth"], json.loads(ro)["auth"]):
            assert c["ok"] >= 300 and c["bad_tag"] == c["replay"] == c["wrong_address"] == 0
    else:
        assert res["counters"]["auth"] is None
    m = read_trace(tmp_path / "m.h5")
    err = m.column("rtt1") - sched.column("rtt2")[:300]
    assert err.min() > -0.05  # never earlier than the relay's delay
    assert set(m.aux) == {"tau1_ms", "tau2_ms", "held_rtt_ms", "held_tau1_ms", "held_tau2_ms"}
    assert np.isfinite(m.aux["held_rtt_ms"][10:]).all()
