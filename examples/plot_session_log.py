"""
A trial's log, read back
========================

``run(..., log=PATH)`` writes the HDF5 session log that ``swarm steer`` writes; ``open_log``
reads it back with its arrays: times, the applied gradient, every chain's position per frame.
Here the swarm's centroid is drawn over the network, coloured by time.
"""

import tempfile
from pathlib import Path

import matplotlib.pyplot as plt

import swarmcli as sw

path = Path(tempfile.mkdtemp()) / "trial.h5"
result = sw.run(sw.Trial(input="autopilot", options={"particles": 300, "seed": 7}), log=path)
print(f"{result.success_percent:.1f} % at the goal after {result.duration_s:.2f} s")

with sw.open_log(path) as log:
    times = log.times_s
    centroid = log.centroid_m() * 1e3  # mm
    gradient = log.gradient_mT_per_m

fig = sw.network_figure("tree5")
ax = fig.axes[0]
points = ax.scatter(centroid[:, 0], centroid[:, 1], c=times, s=6, cmap="plasma", zorder=5)
fig.colorbar(points, ax=ax, label="time (s)", shrink=0.7)

# %%
# The autopilot's command over the trial.

fig, ax = plt.subplots(figsize=(6, 3))
ax.plot(times, gradient[:, 0], label="x")
ax.plot(times, gradient[:, 1], label="y")
ax.set_xlabel("time (s)")
ax.set_ylabel("gradient (mT/m)")
ax.legend()
