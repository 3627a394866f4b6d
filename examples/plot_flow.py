"""
The blood-like flow of a network
================================

``solve_flow`` solves the steady Navier-Stokes flow of a network with scikit-fem (or finds it
in the solve cache, as every trial does) and returns its velocity on the trial's grid.
"""

import numpy as np

import swarmcli as sw

flow = sw.solve_flow("tree5", model="navier-stokes")
speed = np.hypot(flow.velocity[..., 0], flow.velocity[..., 1])
print(f"{flow.model}: inlet {flow.inlet_speed_m_per_s * 1e3:g} mm/s, "
      f"fastest {speed.max() * 1e3:.2f} mm/s on a {flow.grid.shape} grid")
sw.flow_figure("tree5")
