"""``swarm recover`` of a 3-D session's log (version 4): a session killed with SIGKILL while it
records is copied whole up to its last complete frame, as a valid version-4 log with z, that
``swarm replay --verify`` re-runs exactly (recover used to write its frames as 2-D and end
in a ValueError traceback)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import numpy as np

from swarmcli.replay import format as fmt
from swarmcli.replay.reader import LogReader


def _swarm(*args: str, cwd) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "swarmcli", *args], cwd=cwd,
                          capture_output=True, text=True, timeout=300)


def test_a_killed_3d_session_is_recovered_as_version_4_and_verifies(tmp_path):
    log = tmp_path / "killed.h5"
    proc = subprocess.Popen([sys.executable, "-m", "swarmcli", "steer", "--network",
                             "tree5-3d", "--headless", "--real-time", "--particles", "40",
                             "--duration", "30", "--input", "constant:200,100,300",
                             "--seed", "4", "--log", str(log)], cwd=tmp_path,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and not log.exists():
            time.sleep(0.1)
        time.sleep(3.0)  # a few seconds of frames, some flushed
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    checked = _swarm("check", str(log), cwd=tmp_path)
    assert checked.returncode != 0 or "recording" in checked.stdout, checked.stdout
    out = tmp_path / "fixed.h5"
    rec = _swarm("recover", str(log), "-o", str(out), cwd=tmp_path)
    assert rec.returncode == 0, rec.stderr
    ok = _swarm("check", str(out), cwd=tmp_path)
    assert ok.returncode == 0 and "valid swarm-log v4" in ok.stdout, ok.stdout + ok.stderr
    with LogReader(out) as r:
        assert r.dims == 3 and r.frames >= 10
        pos = fmt.decode_positions(r.dataset("positions")[...], r.offset_um)
        assert pos.shape == (r.frames, 40, 3)
        assert np.ptp(pos[..., 2]) > 0  # z was kept, not dropped
    verified = _swarm("replay", str(out), "--verify", cwd=tmp_path)
    assert verified.returncode == 0, verified.stdout + verified.stderr
    assert "difference 0 m" in verified.stdout
