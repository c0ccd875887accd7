"""`lgr <command> ...`: built-in commands plus those registered by the installed services."""

from __future__ import annotations

import sys
from collections.abc import Callable
from importlib.metadata import entry_points

from lgr_common.errors import SettingsError

from lgr_cli import __version__

BUILTINS: dict[str, tuple[str, str]] = {
    "up": ("lgr_cli.up:main", "start all five services locally, supervised (Ctrl-C stops them)"),
    "status": ("lgr_cli.status:main", "one line per service from its heartbeat; exit 0 when all are healthy"),
    "router": ("lgr_cli.router:main", "the Zenoh router of a deployment (TLS, users, access control from settings)"),
    "certs": ("lgr_cli.certs:main", "make a local CA, certificates, passwords and secrets for a secure deployment"),
    "record": ("lgr_cli.observe.bag:record_main", "record the bus into an MCAP file (Foxglove opens it)"),
    "replay": ("lgr_cli.observe.bag:replay_main", "publish an MCAP recording again, at its pace or as fast as possible"),
    "contact-sheet": ("lgr_cli.observe.contact_sheet:main", "a PNG per viewpoint of a recording: 8 views, detections, ranking"),
    "rerun": ("lgr_cli.observe.rerun_view:main", "everything on the bus into Rerun, live (lgr up --rerun starts it)"),
}
"""The launcher's own commands and the bus tools (`lgr_cli.observe`). Everything else is registered
under the `lgr.commands` entry points by the package that owns it: each service its own, and the
evaluation (`apps/lgr-eval`: `eval`, `eval-ranker`, `perception eval|dataset`) its commands, so the
launcher imports none of them. A registered name of two words (`perception eval`) is a command
and its subcommand, looked up before the one-word command (`perception`)."""


def _load(target: str) -> Callable[[list[str]], object]:
    module, _, attr = target.partition(":")
    return getattr(__import__(module, fromlist=[attr]), attr)


def _registered() -> dict[str, object]:
    return {ep.name: ep for ep in entry_points(group="lgr.commands")}


def _usage() -> str:
    lines = [f"usage: lgr <command> [args]   (lgr {__version__})", "", "commands:"]
    registered = _registered()
    width = max(map(len, [*BUILTINS, *registered]))
    for name, (_, text) in BUILTINS.items():
        lines.append(f"  {name:<{width}} {text}")
    for name, ep in sorted(registered.items()):
        if name not in BUILTINS:
            lines.append(f"  {name:<{width}} from {ep.value.split(':')[0].split('.')[0]}")  # type: ignore[attr-defined]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help", "help"):
        print(_usage())
        sys.exit(0 if argv else 2)
    if argv[0] == "--version":
        print(__version__)
        return
    try:
        result = _run(argv)
    except SettingsError as exc:  # a wrong LGR_* setting, or one that does not work: one line, no traceback
        command = " ".join(argv[:2]) if " ".join(argv[:2]) in {*BUILTINS, *_registered()} else argv[0]
        print(f"lgr {command}: invalid setting {exc.message}", file=sys.stderr)
        sys.exit(2)
    if isinstance(result, int):
        sys.exit(result)


def _run(argv: list[str]) -> object:
    command, rest = argv[0], argv[1:]
    registered = _registered()
    if " ".join(argv[:2]) in BUILTINS or " ".join(argv[:2]) in registered:
        command, rest = " ".join(argv[:2]), argv[2:]
    if command in BUILTINS:
        run = _load(BUILTINS[command][0])
    else:
        ep = registered.get(command)
        if ep is None:
            print(f"lgr: unknown command {command!r}\n\n{_usage()}", file=sys.stderr)
            sys.exit(2)
        run = ep.load()  # type: ignore[attr-defined]
    return run(rest)
