"""Network importers: vessel networks from a picture (scikit-image), an SVG drawing
(svgelements) or a DXF drawing (ezdxf), written as network files (schemas/network-v1.md).

The image and CAD libraries are imported here only, lazily, by the module that needs them.
"""
