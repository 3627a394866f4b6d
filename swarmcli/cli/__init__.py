"""The command line, the top layer: the Typer app (``app.py``) and one module per command.

``swarm X`` lives in ``X.py`` (``steer``, ``replay``, ``flow``, ``device``, ``sweep``,
``report``, ``validate``; the log commands info, check, recover and export in ``logs.py``);
``options.py`` holds the options and the error reporting they share. A command parses, calls
one function of the layers below and maps its errors to exit codes; it imports what it needs
when it runs, so that ``swarm --help`` stays fast.
"""
