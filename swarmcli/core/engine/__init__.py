"""One trial's state, simulated time, major steps and outcomes (``simulation``), the particle
state of a batch of trials on the host (``swarm``) and where it runs, cpu or a CUDA GPU
(``backend``).

The top of the model but for ``compile``: may import ``flow``, ``grid``, ``network``,
``kernels`` and ``model``; never the autopilots (``control``), which it knows only by the
gradient they command. It never reads the clock: the live loop passes time in.
"""
