"""Where the recordings go: a file, the SDK's web viewer, a spawned viewer, a viewer at a URL."""

from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path

from lgr_cli.observe.rerun_view.entities import DEFAULT_GRPC_PORT, DEFAULT_WEB_PORT



@dataclass(frozen=True)
class Sink:
    """Where recordings go: `file` (an .rrd), `grpc` (a running viewer's URL), `web` (serve the
    SDK's web viewer and a gRPC server from this process) or `spawn` (start the native viewer)."""

    kind: str
    target: str = ""
    web_port: int = DEFAULT_WEB_PORT
    grpc_port: int = DEFAULT_GRPC_PORT


def parse_sink(text: str) -> Sink:
    """`FILE.rrd`, `rerun+http://HOST:PORT/proxy`, `web[:WEB_PORT[:GRPC_PORT]]` or `spawn`."""
    text = text.strip()
    if text.startswith(("rerun://", "rerun+http://", "rerun+https://")):
        return Sink("grpc", text)
    if text == "spawn":
        return Sink("spawn")
    if text == "web" or text.startswith("web:"):
        parts = text.split(":")[1:]
        try:
            ports = [int(p) for p in parts]
        except ValueError:
            raise ValueError(f"bad Rerun sink {text!r}: web ports must be numbers (web:WEB_PORT:GRPC_PORT)") from None
        return Sink("web", web_port=ports[0] if ports else DEFAULT_WEB_PORT,
                    grpc_port=ports[1] if len(ports) > 1 else DEFAULT_GRPC_PORT)
    if text.endswith(".rrd"):
        return Sink("file", text)
    raise ValueError(f"bad Rerun sink {text!r}: expected FILE.rrd, rerun+http://HOST:PORT/proxy, web or spawn")


def rerun_cli() -> str:
    """The `rerun` binary the SDK's wheel ships (for `rerun rrd merge`)."""
    import rerun_cli as package

    shipped = Path(package.__file__).parent / "rerun"
    return str(shipped) if shipped.is_file() else (shutil.which("rerun") or "rerun")
