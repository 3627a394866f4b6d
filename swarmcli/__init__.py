"""swarm: steer a simulated magnetic microswarm through a vascular network in real time."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("swarmcli")
except PackageNotFoundError:  # running from a source tree that was not installed
    __version__ = "0+unknown"
