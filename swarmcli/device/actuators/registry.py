"""Which actuator a spec ``NAME[:ARGS]`` names: a built-in, or a plugin of the entry-point
group ``swarmcli.actuators`` (a callable ``(args: str, coils: list[str]) -> Actuator``)."""

from __future__ import annotations

from collections.abc import Callable
from importlib import metadata

from swarmcli.device.actuators.base import Actuator, check_coils
from swarmcli.errors import ParameterError

GROUP = "swarmcli.actuators"
Factory = Callable[[str, list[str]], Actuator]


def _tcp(args: str, coils: list[str]) -> Actuator:
    from swarmcli.device.actuators.tcp import open_tcp

    return open_tcp(args, coils)


def _null(args: str, coils: list[str]) -> Actuator:
    from swarmcli.device.actuators.offline import open_null

    return open_null(args, coils)


def _log(args: str, coils: list[str]) -> Actuator:
    from swarmcli.device.actuators.offline import open_log

    return open_log(args, coils)


# name -> (factory, how its spec is written); a plugin of the same name does not replace one
BUILT_IN: dict[str, tuple[Factory, str]] = {
    "tcp": (_tcp, "tcp:HOST:PORT[?timeout=S&connect_timeout=S]"),
    "null": (_null, "null"),
    "log": (_log, "log:FILE"),
}


def plugins() -> dict[str, metadata.EntryPoint]:
    """The entry points of the group, by name (built-in names left out)."""
    found: dict[str, metadata.EntryPoint] = {}
    for point in metadata.entry_points(group=GROUP):
        if point.name not in BUILT_IN:
            found.setdefault(point.name, point)
    return found


def available() -> list[str]:
    """The specs one can give: the built-ins' forms, then each plugin as NAME[:ARGS]."""
    return [usage for _, usage in BUILT_IN.values()] + [
        f"{name}[:ARGS] (plugin {point.value})" for name, point in sorted(plugins().items())]


def open_actuator(spec: str, coils: list[str]) -> Actuator:
    """The actuator ``spec`` names, open (connected) for ``coils``. A bad spec is a
    ParameterError of one line (an unknown name lists the available ones); a rig that refuses
    or does not answer the connection is a DeviceLostError."""
    if not isinstance(spec, str) or not spec:
        raise ParameterError(f"actuator {spec!r}: allowed: {'; '.join(available())}")
    names = list(check_coils(coils))
    name, _, args = spec.partition(":")
    if name in BUILT_IN:
        factory: Callable[[str, list[str]], object] = BUILT_IN[name][0]
        label = name
    else:
        point = plugins().get(name)
        if point is None:
            raise ParameterError(f"actuator {spec!r}: unknown name {name!r}; available: "
                                 f"{'; '.join(available())}")
        label = f"plugin {name} ({point.value})"
        try:
            factory = point.load()
        except Exception as e:  # a plugin that does not import is the user's setup
            raise ParameterError(f"actuator {spec!r}: {label} cannot be loaded: "
                                 f"{type(e).__name__}: {e}") from None
        if not callable(factory):
            raise ParameterError(f"actuator {spec!r}: {label} is not callable")
    actuator = factory(args, names)
    if not isinstance(actuator, Actuator):
        raise ParameterError(f"actuator {spec!r}: {label} returned {type(actuator).__name__}, "
                             "not a swarmcli.device.actuators.Actuator")
    return actuator
