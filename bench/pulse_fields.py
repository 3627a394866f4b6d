"""How well a pulsatile Navier-Stokes inflow's interpolated fields match solved ones.

A pulsatile inflow (``--pulse F:A``) takes the flow of each major step as the steady field at
the step's mean inlet speed (engine.Pulse). Stokes flow is linear in the speed, so scaling is
exact; a Navier-Stokes field is interpolated, linearly in the speed, between the fields
solved at v_f (1 - A), v_f and v_f (1 + A). This script solves tree5 (or --network) at those
three speeds and at the quarter points between them, and prints how far the interpolated
field is from the solved one at each quarter point: the largest difference at a grid node,
relative to the field's largest speed, and the same for plain scaling of the v_f field (what
a Stokes-like assumption would give). Fields come from the user's flow cache (solved once).

    python bench/pulse_fields.py                 # tree5, v_f = 0.02 m/s, A = 0.5
    python bench/pulse_fields.py --flow 0.06 --amplitude 0.5
"""

from __future__ import annotations

import argparse
import json
import os
from dataclasses import replace

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--network", default="tree5")
    ap.add_argument("--flow", type=float, default=0.02, help="v_f, m/s")
    ap.add_argument("--amplitude", type=float, default=0.5)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()

    from swarmcli.core.engine.simulation import Pulse
    from swarmcli.core.flow.field import FlowSpec
    from swarmcli.core.grid.raster import rasterise
    from swarmcli.core.model.params import Params
    from swarmcli.core.network.vessels import load_network
    from swarmcli.session import flowstore

    params = Params(flow_m_per_s=a.flow, pulse_frequency_Hz=1.0, pulse_amplitude=a.amplitude)
    raster = rasterise(load_network(a.network), params.grid_spacing_m)
    spec = FlowSpec("navier-stokes", a.flow, params.mesh_size_m, params.viscosity_Pa_s,
                    params.fluid_density_kg_m3)
    base = flowstore.cached_flow(raster, spec)
    pulse = Pulse.of(params, flowstore.with_pulse_fields(raster, base, spec, params))
    rows = []
    v = a.flow
    for frac in (-0.75, -0.25, 0.25, 0.75):
        speed = v * (1 + a.amplitude * frac)
        solved = flowstore.cached_flow(raster, replace(spec, inlet_speed_m_per_s=speed))
        w = next(j for j in range(len(pulse.speeds) - 1) if speed <= pulse.speeds[j + 1])
        t = (speed - pulse.speeds[w]) / (pulse.speeds[w + 1] - pulse.speeds[w])
        interpolated = (1 - t) * pulse.fields[w] + t * pulse.fields[w + 1]
        top = float(np.abs(solved.velocity).max())
        rows.append({"speed_m_per_s": speed,
                     "interpolated_max_error": float(np.abs(interpolated - solved.velocity).max()
                                                     / top),
                     "scaled_max_error": float(np.abs(base.velocity * speed / v
                                                      - solved.velocity).max() / top)})
    out = {"network": a.network, "flow_m_per_s": v, "amplitude": a.amplitude,
           "load_average": os.getloadavg()[0], "points": rows}
    if a.json:
        print(json.dumps(out))
        return
    print(f"{a.network}, v_f = {v:g} m/s, A = {a.amplitude:g}: largest node difference from "
          "the solved field, relative to its largest speed")
    print("   speed m/s   interpolated   scaled from v_f")
    for r in rows:
        print(f"  {r['speed_m_per_s']:10.5f}   {r['interpolated_max_error']:12.2e}"
              f"   {r['scaled_max_error']:15.2e}")


if __name__ == "__main__":
    main()
