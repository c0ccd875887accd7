"""Typed errors of LGR and their wire codes.

    LgrError                      base; `.info()` gives the ErrorInfo that travels on the wire
    ├── ContractError             a message or request failed validation (also: bad framing)
    ├── SettingsError             a wrong `LGR_*` setting: one line naming variable, value, what is accepted
    │   └── SettingError          one setting that does not work (a refused certificate or password)
    ├── HouseError                a malformed house file: file, JSON path and what is wrong
    ├── PlanningError             A* found no plan
    │   ├── StartOccupied
    │   ├── GoalOccupied
    │   └── NoPathFound
    ├── EpisodeError              a command for an episode that is not loaded
    ├── TransportError            the bus or a peer failed
    │   ├── QueryTimeout          nobody answered a query in time
    │   └── RemoteError           the peer answered with an ErrorInfo
    └── BackendError              a language-model backend failed (after its retries)

Every command result carries `error: ErrorInfo | None`; `raise_for_error` turns one back into
the matching exception class on the caller's side.
"""

from __future__ import annotations

from enum import StrEnum
from typing import Any

from pydantic import BaseModel, ConfigDict, Field


class ErrorCode(StrEnum):
    INVALID_MESSAGE = "invalid_message"
    INVALID_HOUSE = "invalid_house"
    START_OCCUPIED = "start_occupied"
    GOAL_OCCUPIED = "goal_occupied"
    NO_PATH = "no_path"
    NO_EPISODE = "no_episode"
    TIMEOUT = "timeout"
    TRANSPORT = "transport"
    BACKEND = "backend"
    INVALID_SETTING = "invalid_setting"
    INTERNAL = "internal"


class ErrorInfo(BaseModel):
    """An error as it travels on the wire."""

    model_config = ConfigDict(extra="forbid")
    code: ErrorCode
    message: str
    detail: dict[str, Any] = Field(default_factory=dict)


class LgrError(Exception):
    code: ErrorCode = ErrorCode.INTERNAL

    def __init__(self, message: str, **detail: Any) -> None:
        super().__init__(message)
        self.message = message
        self.detail = detail

    def info(self) -> ErrorInfo:
        return ErrorInfo(code=self.code, message=self.message, detail=_jsonable(self.detail))


class ContractError(LgrError):
    code = ErrorCode.INVALID_MESSAGE


class SettingsError(LgrError, ValueError):
    """A process's configuration is wrong; the message is one line naming each wrong variable, its
    value and what is accepted (`LgrSettings.load` raises it, `lgr` prints it and exits 2).
    `.problems` holds one entry per wrong variable."""

    code = ErrorCode.INVALID_SETTING

    def __init__(self, problems: list[str]) -> None:
        super().__init__("; ".join(problems))
        self.problems = list(problems)


class HouseError(LgrError):
    """A malformed house: names the file, the JSON path (`$.walls[3].polygon`) and the problem."""

    code = ErrorCode.INVALID_HOUSE

    def __init__(self, problem: str, *, file: str | None = None, path: str = "$") -> None:
        where = f"{file}: " if file else ""
        super().__init__(f"{where}{path}: {problem}", file=file, path=path, problem=problem)
        self.file, self.path, self.problem = file, path, problem


class PlanningError(LgrError):
    code = ErrorCode.NO_PATH


class StartOccupied(PlanningError):
    code = ErrorCode.START_OCCUPIED


class GoalOccupied(PlanningError):
    code = ErrorCode.GOAL_OCCUPIED


class NoPathFound(PlanningError):
    code = ErrorCode.NO_PATH


class EpisodeError(LgrError):
    code = ErrorCode.NO_EPISODE


class SettingError(SettingsError):
    """One setting that is valid but does not work (a certificate the router refuses, a wrong
    password): the message starts with the `LGR_` variable to fix; `lgr` prints it as one line
    and exits 2, as for any SettingsError."""

    def __init__(self, variable: str, problem: str) -> None:
        super().__init__([f"{variable}: {problem}"])
        self.detail.update(variable=variable, problem=problem)
        self.variable, self.problem = variable, problem


class TransportError(LgrError):
    code = ErrorCode.TRANSPORT


class QueryTimeout(TransportError):
    code = ErrorCode.TIMEOUT


class RemoteError(TransportError):
    """The peer answered with an error; `.remote` is its ErrorInfo."""

    def __init__(self, remote: ErrorInfo, key: str = "") -> None:
        super().__init__(f"{key}: {remote.code}: {remote.message}" if key else remote.message)
        self.remote = remote
        self.code = remote.code


class BackendError(LgrError):
    code = ErrorCode.BACKEND


_BY_CODE: dict[ErrorCode, type[LgrError]] = {
    ErrorCode.INVALID_MESSAGE: ContractError,
    ErrorCode.INVALID_HOUSE: LgrError,
    ErrorCode.START_OCCUPIED: StartOccupied,
    ErrorCode.GOAL_OCCUPIED: GoalOccupied,
    ErrorCode.NO_PATH: NoPathFound,
    ErrorCode.NO_EPISODE: EpisodeError,
    ErrorCode.TIMEOUT: QueryTimeout,
    ErrorCode.TRANSPORT: TransportError,
    ErrorCode.BACKEND: BackendError,
    ErrorCode.INVALID_SETTING: LgrError,
    ErrorCode.INTERNAL: LgrError,
}


def from_info(info: ErrorInfo) -> LgrError:
    """The exception for an ErrorInfo received from a peer."""
    err = _BY_CODE.get(info.code, LgrError)(info.message, **info.detail)
    err.code = info.code
    return err


def _jsonable(detail: dict[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in detail.items():
        out[key] = value if isinstance(value, (str, int, float, bool, type(None), list, dict)) else repr(value)
    return out
