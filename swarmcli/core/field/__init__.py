"""Magnetic field and force of a rig: what the coils make where the chains are.

Owns the rigs (``rig``: the ideal rig of the paper, field maps per coil, multipole models of
point dipoles), their interpolation (tricubic splines of measured maps: ``maps``; closed-form
dipoles: ``mpem``), the actuation matrix and the currents that realise a request by bounded
least squares (``actuation``), and the checks of a measured calibration (``checks``).
SI units throughout: metres, tesla, tesla per metre, amperes; a gradient is the 3x3 matrix
``G[i, j] = dB_i / dx_j``. Imports numpy and scipy only: no other room of ``core``, no I/O
(reading calibration files is ``swarmcli.importers.rig``).
"""
