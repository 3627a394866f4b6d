"""Network importers: vessel networks from a picture (scikit-image), an SVG drawing
(svgelements) or a DXF drawing (ezdxf), written as network files (schemas/network-v1.md).

The image and CAD libraries are imported here only, lazily, by the module that needs them.
"""

import importlib.util

from swarmcli.errors import ParameterError

INSTALL_HINT = "pip install 'swarmcli[import]'"
# import name -> the package to install, per importer
NEEDS = {
    "image": {"skimage": "scikit-image", "networkx": "networkx"},
    "svg": {"svgelements": "svgelements", "skimage": "scikit-image", "networkx": "networkx"},
    "dxf": {"ezdxf": "ezdxf", "skimage": "scikit-image", "networkx": "networkx"},
}


def require(importer: str, command: str) -> None:
    """Stop with one line naming the extra if a library the importer needs is not installed
    (they are the optional extra ``swarmcli[import]``)."""
    missing = [package for module, package in NEEDS[importer].items()
               if importlib.util.find_spec(module) is None]
    if missing:
        which = "which is" if len(missing) == 1 else "which are"
        raise ParameterError(f"{command} needs {', '.join(missing)}, {which} not installed; "
                             f"allowed: install the importers with {INSTALL_HINT}")
