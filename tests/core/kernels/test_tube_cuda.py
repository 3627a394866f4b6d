"""The 3-D minor loop's CUDA kernel against its CPU one, on numba's CUDA simulator (no GPU
needed): the same steps, bit for bit, through the lumen, its walls and its end discs, with
Brownian kicks. The comparison runs in a subprocess with NUMBA_ENABLE_CUDASIM=1 (numba reads
that setting once, when it is first imported, and this process has imported it for the CPU)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from swarmcli.core.engine.tubes import TubeTrial
from swarmcli.core.model.params import Params
from swarmcli.core.network.tubes import load_any
from swarmcli.errors import ParameterError

_COMPARE = """
import json, math, sys
import numpy as np
from swarmcli.core.engine.tubes import TubeTrial
from swarmcli.core.grid.tubes import distances, in_network
from swarmcli.core.model.params import Params
from swarmcli.core.network.tubes import load_any
net = load_any("tree5-3d")
n, steps = int(sys.argv[1]), int(sys.argv[2])
probe = TubeTrial(Params(particles=1), net)
caps = probe.tables.capsules
rng = np.random.default_rng(0)
lo, hi = net.bounds_m()[:, 0], net.bounds_m()[:, 1]
pts = rng.uniform(lo, hi, (20000, 3))
pts = pts[in_network(pts, caps, probe.tables.discs)][:n]
p = Params(particles=len(pts), flow_m_per_s=0.01, gradient_limit_T_per_m=1.0, minor_steps=5,
           dt_s=0.01, brownian="on", particle_diameter_m=20e-9, chain_length=100)
out = {}
for backend in ("cpu", "cuda"):
    t = TubeTrial(p, net, positions=pts, backend=backend)
    on_wall = 0
    for k in range(steps):  # a gradient turning between major steps presses chains on walls
        t.major_step((0.8 * math.cos(0.7 * k), 0.8 * math.sin(0.7 * k), 0.4 * math.cos(k)))
        d, _ = distances(t.positions[t.status == 0], caps)
        gap = (caps.rows[:, 7] - d).max(axis=1)
        on_wall = max(on_wall, int((gap < 2e-5).sum()))  # within a step of a wall
    out[backend] = {"pos": t.positions.tolist(), "status": t.status.tolist(),
                    "t": [None if x != x else x for x in t.exit_time.tolist()],
                    "on_wall": on_wall}
print(json.dumps(out))
"""


def test_the_cuda_kernel_steps_every_chain_as_the_cpu_kernel_on_the_simulator():
    env = {**os.environ, "NUMBA_ENABLE_CUDASIM": "1"}
    done = subprocess.run([sys.executable, "-c", _COMPARE, "60", "60"], env=env,
                          capture_output=True, text=True, timeout=600, check=False)
    assert done.returncode == 0, done.stderr[-2000:]
    out = json.loads(done.stdout)
    cpu, gpu = out["cpu"], out["cuda"]
    assert np.array_equal(np.array(cpu["pos"]), np.array(gpu["pos"]))
    assert cpu["status"] == gpu["status"] and cpu["t"] == gpu["t"]
    left = np.array(cpu["status"])
    assert (left >= 2).sum() >= 5 and len(set(left[left >= 2].tolist())) >= 3  # outlets
    assert cpu["on_wall"] >= 5  # and walls


def test_the_cuda_backend_without_a_gpu_is_one_line():
    if os.environ.get("NUMBA_ENABLE_CUDASIM") == "1":
        pytest.skip("the simulator stands in for a GPU here")
    from numba import cuda

    if cuda.is_available():
        pytest.skip("a GPU is here")
    with pytest.raises(ParameterError, match="no usable CUDA GPU"):
        TubeTrial(Params(particles=1), load_any("tree5-3d"), backend="cuda")
