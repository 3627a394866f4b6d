"""
A network, flat and in space
============================

The paper's network, ``tree5`` (1 inlet, 5 outlets, vessels 1 mm wide and 5 mm long), and its
3-D variant ``tree5-3d`` (branches tilted out of the plane), loaded by name and drawn as
``swarm network show --plot`` draws them.
"""

import swarmcli as sw

net = sw.load_network("tree5")
print(f"{net.name}: inlet {net.inlet}, outlets {', '.join(net.outlets)}, goal {net.goal}")
sw.network_figure(net)

# %%
# The same tree with its branches tilted by 30 degrees: a network of tubes, in three planes.

sw.network_figure("tree5-3d")
