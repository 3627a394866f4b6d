"""Vessel networks: reading and validating a network file (``vessels``), its region and end
caps (``geometry``), what it is made of and what is wrong with it (``info``), and the route
from the inlet to a goal (``route``); 3-D networks of tubes, format version 2 (``tubes``).

Pure geometry (numpy, shapely): imports no kernel, grid, flow or engine, so a network loads
and is checked without numba.
"""
