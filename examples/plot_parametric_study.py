"""
A parametric study in ten lines
===============================

How often does the autopilot bring the swarm to the goal as the gradient limit grows? One
``Trial`` per gradient limit and seed, run on every local core by ``run_many`` (give it
``client=`` a ``dask.distributed.Client`` to run on a cluster), back as a pandas DataFrame.
"""

import matplotlib.pyplot as plt

import swarmcli as sw

limits = [50, 100, 200, 500]
trials = [sw.Trial(input="autopilot", options={"gradient-limit": g, "seed": s,
                                               "particles": 200})
          for g in limits for s in range(3)]
table = sw.run_many(trials)
mean = table.groupby("gradient-limit")["success_percent"].agg(["mean", "std"])
print(mean)

fig, ax = plt.subplots(figsize=(6, 4))
ax.errorbar(mean.index, mean["mean"], yerr=mean["std"], marker="o", capsize=3)
ax.set_xscale("log")
ax.set_xlabel("gradient limit (mT/m)")
ax.set_ylabel("chains at the goal (%)")
ax.set_title("tree5, autopilot, 3 seeds per point")
