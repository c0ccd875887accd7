"""Bounds of a core's config value, written once in the core's dataclass annotation:
`resolution_m: Annotated[float, Gt(0)] = 0.05`. They are plain markers (annotated-types, which
pydantic reads): a setting made from the field (`lgr_common.settings.CoreFields`) is checked
against them when it is read, and the core's own `__post_init__` checks what it must when it is
built directly."""

from annotated_types import Ge, Gt, Le, Lt

__all__ = ["Ge", "Gt", "Le", "Lt"]
