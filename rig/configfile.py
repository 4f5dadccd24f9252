"""Loading TOML configs into strict, validated models with errors that name file and key path."""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any, TypeVar

from pydantic import BaseModel, ConfigDict, ValidationError

from rig.errors import ConfigError

M = TypeVar("M", bound=BaseModel)


class StrictModel(BaseModel):
    """Base of every config model: unknown keys, wrong types and NaN or infinite numbers are
    errors, values are frozen."""

    model_config = ConfigDict(extra="forbid", strict=True, frozen=True, allow_inf_nan=False)


def key_path(loc: tuple[str | int, ...]) -> str:
    """Render a pydantic location as a dotted key path with list indices: ``a.b[2].c``."""
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        elif part.startswith(("function-", "function-after", "union[")):
            continue
        else:
            out += f".{part}" if out else part
    return out or "(top level)"


_TYPE_WORDS = {
    "float_type": "a number",
    "float_parsing": "a number",
    "int_type": "an integer",
    "int_parsing": "an integer",
    "int_from_float": "an integer",
    "string_type": "a string",
    "bool_type": "true or false",
    "list_type": "a list",
    "dict_type": "a table",
    "model_type": "a table",
    "model_attributes_type": "a table",
}


def describe_error(err: dict[str, Any]) -> str:
    """One human sentence for one pydantic error: what was expected and what was found."""
    kind = err["type"]
    ctx = err.get("ctx", {})
    found = err.get("input")
    if kind == "extra_forbidden":
        return "unknown key"
    if kind == "missing":
        return "required key is missing"
    bounds = {
        "greater_than": ("gt", ">"),
        "greater_than_equal": ("ge", ">="),
        "less_than": ("lt", "<"),
        "less_than_equal": ("le", "<="),
    }
    if kind in bounds:
        name, sign = bounds[kind]
        bound = ctx[name]
        shown = f"{bound:g}" if isinstance(bound, float) else bound
        return f"must be {sign} {shown}, got {found!r}"
    if kind in _TYPE_WORDS:
        return f"expected {_TYPE_WORDS[kind]}, got {type(found).__name__} {found!r}"
    if kind == "literal_error":
        return f"expected one of {ctx.get('expected')}, got {found!r}"
    if kind in ("too_short", "too_long"):
        return f"{err['msg'].lower()}, got {found!r}"
    message = err["msg"].removeprefix("Value error, ")
    if found is None or isinstance(found, dict):  # a table's own check names what it found
        return message
    return f"{message}, got {found!r}"


def format_validation_error(path: Path | str, error: ValidationError) -> str:
    """All errors of one validation, one line each: ``FILE: key.path: what``."""
    lines = [f"{path}: {key_path(e['loc'])}: {describe_error(e)}" for e in error.errors()]
    return "\n".join(lines)


def read_toml(path: Path) -> dict[str, Any]:
    """Parse a TOML file; a missing file or a syntax error becomes a ConfigError naming it."""
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such config file") from None
    except IsADirectoryError:
        raise ConfigError(f"{path}: is a directory, expected a TOML file") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path}: not UTF-8 text, expected a TOML file ({exc.reason} at byte "
                          f"{exc.start})") from None


def validate(model: type[M], data: dict[str, Any], source: Path | str) -> M:
    """Validate ``data`` as ``model``; errors name ``source`` and the key path."""
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(format_validation_error(source, exc)) from None


def load_config(path: Path | str, model: type[M]) -> M:
    """Read a TOML file and validate it as ``model`` (the ``kind`` key, if any, is dropped)."""
    path = Path(path)
    data = read_toml(path)
    data.pop("kind", None)
    return validate(model, data, path)
