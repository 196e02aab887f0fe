"""The `wheelchair-view` command: serve the chair's screen on 127.0.0.1:8405 and print its URL (with the token).

    wheelchair-view [--config FILE] [--socket PATH] [--listen HOST:PORT] [--allow-remote] [--token-file PATH]

The socket and the listen address come from the daemon's config (`[control]
socket`, `[view] listen`) unless given. A listen address beyond loopback is
refused unless `--allow-remote` (or `[view] allow_remote = true`) says so:
anyone on that network could then watch the chair and press stop, and anyone
who learns the token could drive it. Exit codes: 0 on SIGTERM/SIGINT, 1 when
the address cannot be bound, 2 on bad arguments or a bad config.
"""

from __future__ import annotations

import argparse
import asyncio
import signal
import sys
from collections.abc import Sequence
from pathlib import Path

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_USAGE = 2


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="wheelchair-view", description="The chair's screen: a live map in the browser.")
    p.add_argument("--config", type=Path, help="the daemon's config file (its [control] socket and [view] table)")
    p.add_argument("--socket", help="the daemon's control socket (default: the config's, or /run/wheelchaird/control.sock)")
    p.add_argument("--listen", help="HOST:PORT to serve on (default 127.0.0.1:8405)")
    p.add_argument("--allow-remote", action="store_true",
                   help="allow a non-loopback --listen address (see docs/deploy.md for the risk)")
    p.add_argument("--token-file", type=Path, help="where to write the token (default $RUNTIME_DIRECTORY/token)")
    p.add_argument("--log-level", default="info", choices=("debug", "info", "warning", "error"))
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        from aiohttp import web  # noqa: F401  (the [view] extra)
    except ImportError:
        print("wheelchair-view: aiohttp is missing: install the view extra (pip install 'wheelchaird[view]')",
              file=sys.stderr)
        return EXIT_USAGE
    from wheelchaird.control import ControlSettings
    from wheelchaird.errors import ConfigError
    from wheelchaird.view.settings import ViewSettings, is_loopback, parse_listen

    settings = ViewSettings()
    socket_path = ControlSettings().socket
    if args.config is not None:
        from wheelchaird.config import load_config

        try:
            config = load_config(args.config)
        except ConfigError as exc:
            print(f"wheelchair-view: bad configuration:\n{exc}", file=sys.stderr)
            return EXIT_USAGE
        settings = config.view
        socket_path = config.control.socket
    socket_path = args.socket or socket_path
    listen = args.listen or settings.listen
    try:
        host, port = parse_listen(listen)
    except ValueError as exc:
        print(f"wheelchair-view: --listen: {exc}", file=sys.stderr)
        return EXIT_USAGE
    allow_remote = args.allow_remote or settings.allow_remote
    if not is_loopback(host) and not allow_remote:
        print(f"wheelchair-view: --listen {listen} is beyond loopback: add --allow-remote if you mean it "
              "(anyone on that network sees the chair and can stop it)", file=sys.stderr)
        return EXIT_USAGE
    from wheelchaird.logs import configure_logging
    from wheelchaird.view.access import default_token_path, write_token

    configure_logging(args.log_level)
    token_path = args.token_file or (Path(settings.token_file) if settings.token_file else default_token_path())
    try:
        token = write_token(token_path)
    except OSError as exc:
        print(f"wheelchair-view: cannot write the token file {token_path}: {exc.strerror or exc}", file=sys.stderr)
        return EXIT_FAILED
    return asyncio.run(_serve(host, port, socket_path, token, token_path, local_only=is_loopback(host)))


async def _serve(host: str, port: int, socket_path: str, token: str, token_path: Path, *, local_only: bool) -> int:
    from aiohttp import web

    from wheelchaird.view.app import make_app
    from wheelchaird.view.link import DaemonLink

    app = make_app(DaemonLink(socket_path), token, local_only=local_only)
    runner = web.AppRunner(app, handle_signals=False)
    await runner.setup()
    site = web.TCPSite(runner, host, port)
    try:
        await site.start()
    except OSError as exc:
        await runner.cleanup()
        print(f"wheelchair-view: cannot listen on {host}:{port}: {exc.strerror or exc}", file=sys.stderr)
        return EXIT_FAILED
    bound = site._server.sockets[0].getsockname() if site._server and site._server.sockets else (host, port)  # type: ignore[union-attr]
    shown = f"[{bound[0]}]" if ":" in str(bound[0]) else str(bound[0])
    print(f"wheelchair-view: the chair's screen is at http://{shown}:{bound[1]}/?token={token}", flush=True)
    print(f"wheelchair-view: token in {token_path} (mode 0640); daemon socket {socket_path}", flush=True)
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGTERM, signal.SIGINT):
        loop.add_signal_handler(sig, stop.set)
    try:
        await stop.wait()
    finally:
        await runner.cleanup()
    return EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
