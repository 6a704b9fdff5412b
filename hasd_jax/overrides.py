"""Settings written on a command line, read into the types of the config fields they name.

`--set group.name=value` (the CLI's, and the experiments' for their groups) reaches every field of a
config, the method's options and the env's included, in the field's own type: an integer field takes
an integer, a float field a finite number (or inf where the field allows it), a flag true or false,
a tuple its items. `--sweep key=v1,v2` takes per-run fields only. Each bad item is one ConfigError line.
"""
from __future__ import annotations

import ast
import math
import re
from typing import Any

from hasd_jax import config
from hasd_jax.errors import ConfigError

# words a shell user writes for Python's literals
_WORDS = {"true": True, "false": False, "none": None}
# float fields whose value may be infinite (a teacher that never draws, no skip threshold)
INFINITE_OK = ("feedback.teacher_beta", "feedback.skip_threshold")


def parse_numbers(text: str | None, what: str, kind: type = float) -> tuple | None:
    """'0,0.2' (or '0, 0.2', '0 0.2') -> (0.0, 0.2); None or '' -> None; `kind=int` for integers.
    An empty item ('0.1,,0.2', '0.1,') is an error, like any other that is not a number."""
    if text is None or str(text).strip() == "":
        return None
    noun = "integers" if kind is int else "numbers"
    items = re.split(r"\s*,\s*|\s+", str(text).strip())
    if "" in items:
        raise ConfigError(f"{what} must be comma-separated {noun}, got {text!r} (an empty item)")
    try:
        return tuple(kind(x) for x in items)
    except ValueError:
        raise ConfigError(f"{what} must be comma-separated {noun}, got {text!r}") from None


def _split(item: str) -> tuple[str, str]:
    if "=" not in item:
        raise ConfigError(f"override {item!r} must look like group.name=value")
    key, text = item.split("=", 1)
    return key.strip(), text.strip()


def _number(key: str, text: str, integer: bool) -> int | float:
    try:
        value = float(text)
    except ValueError:
        raise ConfigError(f"{key} must be {'an integer' if integer else 'a number'}, got {text!r}") from None
    if integer:
        if not (math.isfinite(value) and value.is_integer() and re.fullmatch(r"[+-]?\d+", text.replace("_", ""))):
            raise ConfigError(f"{key} must be an integer, got {text!r}")
        return int(text.replace("_", ""))
    if math.isnan(value) or (math.isinf(value) and key not in INFINITE_OK):
        raise ConfigError(f"{key} must be a finite number, got {text!r}")
    return value


def typed_value(key: str, text: str, kind: str) -> Any:
    """`text` as a value of the annotation `kind` ('int', 'float', 'float | None', 'bool', 'str',
    'tuple[int, ...]', ...); one ConfigError line naming `key` otherwise."""
    word = text.lower()
    if kind.endswith("| None") or kind.startswith("None |"):
        if word == "none":
            return None
        kind = kind.replace("| None", "").replace("None |", "").strip()
    if kind == "bool":
        if word not in ("true", "false"):
            raise ConfigError(f"{key} must be true or false, got {text!r}")
        return word == "true"
    if kind in ("int", "float"):
        return _number(key, text, kind == "int")
    if kind.startswith("tuple["):
        inner = "int" if kind.startswith("tuple[int") else "float"
        items = [t for t in re.split(r"\s*,\s*|\s+", text.strip("()[] ")) if t]
        return tuple(_number(key, t, inner == "int") for t in items)
    if kind == "str":
        return text
    try:
        return ast.literal_eval(text)
    except (ValueError, SyntaxError):
        return _WORDS.get(word, text)


def parse_overrides(items: tuple[str, ...] | list[str], method: str, env: str) -> dict[str, Any]:
    """`group.name=value` items as {key: value in the field's type} for a group of `method` on `env`
    (an unknown key is left for `config.make_config` to name)."""
    out: dict[str, Any] = {}
    for item in items:
        key, text = _split(item)
        kind = config.field_type(key, method, env)
        out[key] = typed_value(key, text, kind) if kind is not None else text
    return out


def parse_sweep(items: tuple[str, ...] | list[str], cfg: config.TrainConfig) -> tuple:
    """`key=v1,v2` items as the product of their values (`config.sweep_variants`); () for none."""
    grid = parse_sweep_grid(items, cfg)
    return config.sweep_variants(grid, cfg) if grid else ()


def parse_sweep_grid(items: tuple[str, ...] | list[str], cfg: config.TrainConfig,
                     grid: dict[str, tuple] | None = None) -> dict[str, tuple]:
    """`key=v1,v2` items as {key: values in the field's type}, added to `grid` (a key given twice is an error)."""
    grid = dict(grid or {})
    for item in items:
        key, eq, text = item.partition("=")
        if not eq or not key:
            raise ConfigError(f"sweep {item!r} must look like group.name=v1,v2")
        if key in grid:
            raise ConfigError(f"sweep {key} is given twice")
        values = re.split(r"\s*,\s*", text.strip())
        if values == [""]:
            raise ConfigError(f"sweep {key} has no values")
        if "" in values:
            raise ConfigError(f"sweep {key}={text!r} has an empty item")
        grid[key] = tuple(config.parse_sweep_value(key, v, cfg) for v in values)
    return grid
