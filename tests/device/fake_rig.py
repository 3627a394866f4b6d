"""A fake rig for the actuator tests: a TCP server in a process of its own that records every
line it gets, with its arrival time, and acknowledges it as a rig would (schemas/actuator-tcp-
v1.md); told to, it stalls (stops acknowledging) or drops the connection after N lines.

    python tests/device/fake_rig.py --record FILE [--stall-after N] [--drop-after N]
        [--gone-after-drop] [--lifetime S]

It listens on a free port of 127.0.0.1 and prints the port on its first line of stdout. Each
record is one JSON line ``{"arrival_s": time.monotonic(), "connection": K, "line": TEXT}``,
written and flushed before the line is acknowledged, so that a client that got the ack finds
the record. Connections are served one after another (connection 0, 1, ...).
``--stall-after N``: the first N lines (of all connections) are acknowledged, later ones only
recorded. ``--drop-after N``: connection 0 is closed after its Nth line is acknowledged; with
``--gone-after-drop`` the server stops listening then and exits (a rig switched off). Standard
library alone: a test starts it with subprocess.
"""

from __future__ import annotations

import argparse
import json
import socket
import sys
import time


def serve(args: argparse.Namespace) -> None:
    server = socket.create_server(("127.0.0.1", 0))
    server.settimeout(0.2)
    print(server.getsockname()[1], flush=True)
    end = time.monotonic() + args.lifetime
    lines = 0
    connection = 0
    with open(args.record, "a", encoding="utf-8") as record:
        while time.monotonic() < end:
            try:
                conn, _ = server.accept()
            except TimeoutError:
                continue
            conn.settimeout(0.2)
            buffer = b""
            got = 0
            dropped = False
            with conn:
                while time.monotonic() < end:
                    try:
                        data = conn.recv(4096)
                    except TimeoutError:
                        continue
                    except OSError:
                        break
                    if not data:
                        break
                    buffer += data
                    while b"\n" in buffer:
                        raw, buffer = buffer.split(b"\n", 1)
                        arrival = time.monotonic()
                        record.write(json.dumps({"arrival_s": arrival, "connection": connection,
                                                 "line": raw.decode()}) + "\n")
                        record.flush()
                        lines += 1
                        got += 1
                        if args.stall_after is None or lines <= args.stall_after:
                            seq = json.loads(raw)["seq"]
                            conn.sendall((json.dumps({"ack": seq}) + "\n").encode())
                        if connection == 0 and args.drop_after is not None and \
                                got >= args.drop_after:
                            dropped = True
                            break
                    if dropped:
                        break
            connection += 1
            if dropped and args.gone_after_drop:
                server.close()
                return
    server.close()


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--record", required=True)
    parser.add_argument("--stall-after", type=int, default=None)
    parser.add_argument("--drop-after", type=int, default=None)
    parser.add_argument("--gone-after-drop", action="store_true")
    parser.add_argument("--lifetime", type=float, default=120.0,
                        help="seconds after which it exits, whatever happens")
    serve(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
