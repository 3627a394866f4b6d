"""Error types of swarm: one per failure family, each with its exit code and a one-line message.

The CLI prints ``str(error)`` on one line to stderr and exits with ``error.exit_code``. Library
code raises these instead of printing; no other module decides exit codes.
"""

from __future__ import annotations

# Exit codes shared by every command.
EXIT_OK = 0
EXIT_FAILURE = 1  # a runtime failure that is not the user's input
EXIT_BAD_INPUT = 2  # bad option, parameter, config, network, script or file
EXIT_DEVICE = 3  # the haptic device failed or went away
EXIT_INTERRUPTED = 130  # Ctrl-C


class SwarmError(Exception):
    """Base of every error swarm reports to a user; carries a one-line message and an exit code."""

    exit_code = EXIT_FAILURE

    def __init__(self, message: str):
        # One line: a message that spans lines would break the "one clear line" contract.
        super().__init__(" ".join(str(message).split()))

    @property
    def message(self) -> str:
        return str(self)


class ParameterError(SwarmError, ValueError):
    """A physical or numerical parameter is NaN, infinite, of the wrong type or out of range."""

    exit_code = EXIT_BAD_INPUT


class ConfigError(SwarmError):
    """A config file cannot be read, is not TOML, or holds an unknown key."""

    exit_code = EXIT_BAD_INPUT


class NetworkError(SwarmError):
    """A network file is unreadable or describes an invalid vessel network."""

    exit_code = EXIT_BAD_INPUT


class InputSpecError(SwarmError):
    """An ``--input`` value or a gradient script is malformed."""

    exit_code = EXIT_BAD_INPUT


class FlowFieldError(SwarmError):
    """A flow field cannot be built, read or does not match the network grid."""

    exit_code = EXIT_BAD_INPUT


class LogFileError(SwarmError):
    """A session log is unreadable, of an unknown version, truncated or corrupt."""

    exit_code = EXIT_BAD_INPUT


class DeviceError(SwarmError):
    """The haptic device is missing, busy, not permitted, or was lost during a session."""

    exit_code = EXIT_DEVICE


class DeviceNotFoundError(DeviceError):
    """No Falcon is connected, or none matches the requested index or serial number."""


class DevicePermissionError(DeviceError):
    """The operating system denies access to the Falcon (on Linux: no udev rule)."""


class DeviceBusyError(DeviceError):
    """Another program or a kernel driver holds the Falcon's USB interface."""


class DeviceLostError(DeviceError):
    """The Falcon stopped answering USB requests (unplugged, powered off, reset)."""


class FirmwareLoadError(DeviceError):
    """The Falcon did not take a valid firmware image after every retry."""


class FirmwareError(SwarmError):
    """A firmware image is missing, unreadable or not a valid boot table."""

    exit_code = EXIT_BAD_INPUT


class UsbBackendError(SwarmError):
    """``SWARM_USB_BACKEND`` does not name an importable callable that returns a backend."""

    exit_code = EXIT_BAD_INPUT


class TrackError(SwarmError):
    """A video, its frames or a tracking option cannot be used (``swarm track``)."""

    exit_code = EXIT_BAD_INPUT


class RigError(SwarmError):
    """A rig calibration or a request of it cannot be used (``swarm rig``, ``--rig``)."""

    exit_code = EXIT_BAD_INPUT


class DiskFullError(SwarmError):
    """A file could not be written for want of room: its disk or the user's quota is full
    (ENOSPC, EDQUOT), or the process's file-size limit (``ulimit -f``, EFBIG) was reached.
    A runtime failure (exit 1); what was written before it is kept."""

    exit_code = EXIT_FAILURE
    ERRNO_NAMES = ("ENOSPC", "EDQUOT", "EFBIG")

    @classmethod
    def matches(cls, error: BaseException | None) -> bool:
        """Whether ``error`` is an OSError of a full disk, a quota or a file-size limit."""
        import errno

        return (isinstance(error, OSError) and error.errno is not None
                and errno.errorcode.get(error.errno) in cls.ERRNO_NAMES)

    @staticmethod
    def room(path: object) -> str:
        """How much room ``path``'s folder has, e.g. '0 B free on its disk; the file-size
        limit (ulimit -f) is 153.6 kB', as far as the system says."""
        import os
        import shutil

        folder = os.path.dirname(os.path.abspath(os.fspath(path)))  # type: ignore[call-overload]
        parts = []
        try:
            parts.append(f"{_bytes(shutil.disk_usage(folder).free)} free on its disk")
        except OSError:
            pass
        try:
            import resource

            soft = resource.getrlimit(resource.RLIMIT_FSIZE)[0]
            if soft != resource.RLIM_INFINITY:
                parts.append(f"the file-size limit (ulimit -f) is {_bytes(soft)}")
        except (ImportError, AttributeError, OSError, ValueError):  # not on POSIX
            pass
        return "; ".join(parts) or "the free space is not known"

    @classmethod
    def of(cls, what: str, path: object, error: OSError, then: str = "") -> DiskFullError:
        """'cannot write WHAT PATH: REASON (ROOM); THEN' for an OSError of ``matches``."""
        reason = error.strerror or str(error)
        tail = f"; {then}" if then else ""
        return cls(f"cannot write {what} {path}: {reason} ({cls.room(path)}){tail}")


def _bytes(n: float) -> str:
    """A size in bytes for people: 0 B, 512 B, 153.6 kB, 12.3 GB (powers of 1000)."""
    if n < 1000:
        return f"{n:.0f} B"
    for unit in ("kB", "MB", "GB"):
        n /= 1000
        if n < 1000:
            return f"{n:.1f} {unit}"
    return f"{n / 1000:.1f} TB"
