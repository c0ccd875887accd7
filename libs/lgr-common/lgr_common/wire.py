"""Binary framing of messages on the bus.

    frame = b"LGR" + version byte
            | u8 type-name length | type name (ASCII, the model's class name)
            | u32 blob count n | n × u32 blob lengths
            | u32 body length | body (the model as JSON, each blob as {"$blob": i})
            | the n blobs' raw bytes, in order

All integers little-endian. Images and arrays stay raw bytes: no base64, no JSON number lists.
The body is written and parsed by pydantic's Rust core. `decode` checks the frame and the model
and raises ContractError saying what is wrong.
"""

from __future__ import annotations

import struct
from typing import TypeVar

from pydantic import ValidationError

from lgr_common.errors import ContractError
from lgr_common.messages.base import BLOB_CONTEXT, Message

M = TypeVar("M", bound=Message)

MAGIC = b"LGR\x01"
_U8 = struct.Struct("<B")
_U32 = struct.Struct("<I")


def encode(message: Message) -> bytes:
    blobs: list[bytes] = []
    body = message.model_dump_json(context={BLOB_CONTEXT: blobs}).encode()
    name = type(message).__name__.encode("ascii")
    head = b"".join([
        MAGIC, _U8.pack(len(name)), name, _U32.pack(len(blobs)),
        struct.pack(f"<{len(blobs)}I", *map(len, blobs)), _U32.pack(len(body)),
    ])
    return b"".join([head, body, *blobs])


def decode(model: type[M], payload: bytes | bytearray | memoryview) -> M:
    view = memoryview(payload)
    try:
        if view[: len(MAGIC)] != MAGIC:
            raise ContractError(f"not an LGR frame (expected {model.__name__}, got {len(view)} bytes)")
        at = len(MAGIC)
        (name_len,) = _U8.unpack_from(view, at)
        name = bytes(view[at + 1 : at + 1 + name_len]).decode("ascii", errors="replace")
        at += 1 + name_len
        if name != model.__name__:
            raise ContractError(f"expected a {model.__name__} message, got {name!r}")
        (count,) = _U32.unpack_from(view, at)
        if count > 10_000:
            raise ContractError(f"malformed LGR frame: {count} blobs")
        lengths = struct.unpack_from(f"<{count}I", view, at + 4)
        at += 4 + 4 * count
        (body_len,) = _U32.unpack_from(view, at)
        at += 4
    except struct.error:
        raise ContractError(f"truncated LGR frame header ({len(view)} bytes)") from None
    end = at + body_len
    if end + sum(lengths) != len(view):
        raise ContractError(
            f"LGR frame size mismatch: header announces {end + sum(lengths)} bytes, frame has {len(view)}"
        )
    blobs = []
    for n in lengths:
        blobs.append(bytes(view[end : end + n]))
        end += n
    try:
        return model.model_validate_json(bytes(view[at : at + body_len]), context={BLOB_CONTEXT: blobs})
    except ValidationError as exc:
        raise ContractError(f"invalid {model.__name__}: {_first_errors(exc)}") from None


def _first_errors(exc: ValidationError, limit: int = 3) -> str:
    parts = []
    for err in exc.errors()[:limit]:
        where = ".".join(str(p) for p in err["loc"]) or "$"
        parts.append(f"{where}: {err['msg']}")
    more = exc.error_count() - limit
    return "; ".join(parts) + (f" (+{more} more)" if more > 0 else "")


def type_name(payload: bytes | bytearray | memoryview) -> str:
    """The model name a frame announces (read from its header, nothing validated), for tools
    that take every key (`lgr record`, `lgr rerun`). Raises ContractError on a non-LGR frame."""
    view = memoryview(payload)
    if len(view) < len(MAGIC) + 1 or view[: len(MAGIC)] != MAGIC:
        raise ContractError(f"not an LGR frame ({len(view)} bytes)")
    name_len = view[len(MAGIC)]
    if len(view) < len(MAGIC) + 1 + name_len:
        raise ContractError(f"truncated LGR frame header ({len(view)} bytes)")
    return bytes(view[len(MAGIC) + 1 : len(MAGIC) + 1 + name_len]).decode("ascii", errors="replace")
