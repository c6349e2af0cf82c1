"""``capsule-rig serve``: the operator REST API and console on uvicorn."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from rig.api.auth import TOKEN_ENV, TokenFileError, is_loopback, load_or_create_token


def _port(text: str) -> int:
    try:
        port = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--port {text!r} is not an integer; allowed: 1..65535") from None
    if not 1 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"--port {port} is outside the allowed range 1..65535")
    return port


def register(commands: argparse._SubParsersAction) -> None:
    parser = commands.add_parser(
        "serve",
        help="serve the operator REST API and console",
        description=(
            "Serve the operator REST API (OpenAPI docs at /docs) and the operator console (/) on "
            "uvicorn. Endpoints that change state need the bearer token from "
            f"{TOKEN_ENV} or from the token file in the data folder, made on first start."
        ),
    )
    parser.add_argument("--rig", choices=("sim", "bench"), default="sim", help="the digital twin or the real bench (default: sim)")
    parser.add_argument("--host", default="127.0.0.1", help="address to bind (default: 127.0.0.1, loopback only)")
    parser.add_argument("--port", type=_port, default=8000, help="TCP port (default: 8000)")
    parser.add_argument("--config", type=Path, help="rig configuration file (TOML); required for --rig bench")
    parser.add_argument("--data", type=Path, default=None, help="data folder: recordings, run index, token file (default: $CAPSULE_RIG_DATA or ./runs)")
    parser.set_defaults(handler=run_serve)


def run_serve(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    from rig.api import create_app
    from rig.api.server import ApiServer
    from rig.api.service import RigService, ServiceConfigError

    from rig.campaign import default_data_dir

    args.data = args.data or default_data_dir()
    try:
        token = load_or_create_token(args.data)
        service = RigService.from_options(args.rig, args.config, args.data)
    except (TokenFileError, ServiceConfigError) as error:
        print(f"capsule-rig serve: {error}", file=sys.stderr)
        return 2
    host_shown = f"[{args.host}]" if ":" in args.host else args.host
    print(f"capsule-rig serve: {args.rig} rig, data in {args.data.resolve()}", flush=True)
    if token.path is None:
        print(f"capsule-rig serve: bearer token from {TOKEN_ENV}", flush=True)
    else:
        print(f"capsule-rig serve: bearer token in {token.path.resolve()}", flush=True)
    if not is_loopback(args.host):
        print(f"capsule-rig serve: listening beyond loopback on {args.host}; every endpoint needs the token from other hosts", flush=True)
    print(f"capsule-rig serve: console http://{host_shown}:{args.port}/  API docs http://{host_shown}:{args.port}/docs", flush=True)
    server = ApiServer(create_app(service, token), host=args.host, port=args.port, log_level="info", timeout_graceful_shutdown=5)
    server.run()
    return 0
