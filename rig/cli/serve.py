"""``capsule-rig serve``: the operator REST API and console on uvicorn."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from rig.cli.data_folder import add_data_option, data_folder

COMMANDS = {"serve": "serve the operator REST API and console"}


def _port(text: str) -> int:
    try:
        port = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--port {text!r} is not an integer; allowed: 1..65535") from None
    if not 1 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"--port {port} is outside the allowed range 1..65535")
    return port


def register(commands: argparse._SubParsersAction) -> None:
    """Add ``serve``."""
    from rig.api.auth import TOKEN_ENV

    parser = commands.add_parser(
        "serve",
        help=COMMANDS["serve"],
        description=(
            "Serve the operator REST API (OpenAPI docs at /docs) and the operator console (/) on "
            "uvicorn. Endpoints that change state need the bearer token from "
            f"{TOKEN_ENV} or from the token file in the data folder, made on first start."
        ),
    )
    parser.add_argument("--rig", choices=("sim", "bench"), default="sim", help="the digital twin or the real bench (default: sim)")
    parser.add_argument("--host", default="127.0.0.1", help="address to bind (default: 127.0.0.1, loopback only)")
    parser.add_argument("--allowed-host", action="append", default=[], metavar="NAME",
                        help="a further name the Host header may carry (repeatable), e.g. the name operators browse to when bound beyond loopback")
    parser.add_argument("--port", type=_port, default=8000, help="TCP port (default: 8000)")
    parser.add_argument("--config", type=Path, help="rig configuration file (TOML); required for --rig bench")
    add_data_option(parser, out_alias=False,
                    help="data folder: recordings, run index, token file (default $CAPSULE_RIG_DATA, else ./runs)")
    parser.add_argument("--no-connect", action="store_true", help="do not connect the rig at start (connect later with POST /rig/connect or the console)")
    parser.set_defaults(handler=run_serve)


def _listen(host: str, port: int):
    """The listening socket, bound before uvicorn starts so a busy port is a clear error."""
    import socket

    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind((host, port))
    except OSError:
        sock.close()
        raise
    return sock


def _fail(message: str) -> int:
    print(f"capsule-rig serve: error: {message}", file=sys.stderr)
    return 2


def run_serve(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    from rig.api import create_app
    from rig.api.auth import TOKEN_ENV, TokenFileError, is_loopback, load_or_create_token
    from rig.api.guard import server_names
    from rig.api.server import ApiServer
    from rig.api.service import RigService, ServiceConfigError

    data = data_folder(args, "serve")
    try:
        token = load_or_create_token(data)
        service = RigService.from_options(args.rig, args.config, data)
    except (TokenFileError, ServiceConfigError) as error:
        return _fail(str(error))
    except OSError as error:
        return _fail(f"data folder {data}: {error.strerror or error}")
    try:
        sock = _listen(args.host, args.port)
    except OSError as error:
        return _fail(f"cannot listen on {args.host}:{args.port}: {error.strerror or error}")
    host_shown = f"[{args.host}]" if ":" in args.host else args.host
    print(f"capsule-rig serve: {args.rig} rig, data in {data.resolve()}", flush=True)
    if token.path is None:
        print(f"capsule-rig serve: bearer token from {TOKEN_ENV}", flush=True)
    else:
        print(f"capsule-rig serve: bearer token in {token.path.resolve()}", flush=True)
    allowed_hosts = server_names(args.host, tuple(args.allowed_host))
    if not is_loopback(args.host):
        print(f"capsule-rig serve: listening beyond loopback on {args.host}; every endpoint but the emergency stop needs "
              f"the token from other hosts; Host names accepted: {', '.join(allowed_hosts)}", flush=True)
    print(f"capsule-rig serve: console http://{host_shown}:{args.port}/  API docs http://{host_shown}:{args.port}/docs", flush=True)
    app = create_app(service, token, connect_on_start=not args.no_connect, allowed_hosts=allowed_hosts)
    server = ApiServer(app, log_level="info", timeout_graceful_shutdown=5)
    with sock:
        server.run(sockets=[sock])
    if service.release_failures:
        return _fail("stopped, but the coil is NOT confirmed safe: " + "; ".join(service.release_failures))
    print("capsule-rig serve: stopped; PWM stopped and supply output off", flush=True)
    return 0
