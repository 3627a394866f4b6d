"""What runs a trial: settings, flow fields on disk, the shared setup, and the loops.

``settings`` merges defaults, a config file and options; ``flowstore`` keeps flow fields (field
files, the solve cache); ``setup`` builds what every trial needs (raster and flow, the engine,
the log); ``headless`` runs one trial as fast as it goes; ``realtime`` is the major loop paced
by the wall clock; ``steering`` opens a live session (input, log, view) around it; ``verify``
re-runs a recorded session. The process's signals are ``swarmcli.signals``.
"""
