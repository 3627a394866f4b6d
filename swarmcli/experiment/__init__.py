"""Experiments in: a lab's videos of the real swarm tracked into experiment logs.

Owns the tracking pipeline (``track``: background, threshold, particles, centre of mass and
spread per frame), the pixel-to-mm map (``scale``: a scale, a scale bar, a registration) and
the run of one video into a log (``run``). It stands above the session layer (to compare with
and seed simulations) and may import session, plots, replay, device (``device.camera`` reads
the frames), core and the leaves; scikit-image and scipy.ndimage do the image work.
"""
