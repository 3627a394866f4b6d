"""Presentation of live steering: what the view shows (``state``), the braille canvas, the display.

``state`` (the ``ViewState`` snapshot, the ``View`` protocol, ``NoView``) and ``canvas`` are
pure numpy; ``terminal`` draws with rich and is the only module of swarm that imports it.
"""
