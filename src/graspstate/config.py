"""One base for every options dataclass: documented, typed fields, one loader, generated CLI flags.

A config is a dataclass that derives from :class:`Config` and declares its fields with
:func:`option`::

    @dataclass(frozen=True)
    class ExperimentConfig(Config):
        sliding_force_n: float = option(5.0, "force of the sliding preset (N)", gt=0)
        camera_size: int | None = option(None, "render size; None: the model's image size", min=8)

Construction checks every field against its type hint and its range (``min``/``max``: inclusive,
``gt``/``lt``: exclusive, ``choices``), refuses non-finite numbers, turns mappings into nested
configs and lists into the declared tuple/list, then calls :meth:`Config.validate` for checks
that involve several fields. :meth:`Config.from_dict` / :meth:`Config.from_yaml` name unknown keys
and the file. :func:`add_config_arguments` makes one command-line flag per field, with the field's
help and default, so a new field appears on the command line without a second edit.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import types
import typing
from collections.abc import Mapping
from dataclasses import MISSING, fields
from pathlib import Path
from typing import Any, ClassVar, TypeVar, Union

import yaml


class ConfigError(ValueError):
    """A configuration value or key is wrong; the message names it and what was expected."""


C = TypeVar("C", bound="Config")


def option(default: Any = MISSING, help: str = "", *, default_factory: Any = MISSING, min: float | None = None,
           max: float | None = None, gt: float | None = None, lt: float | None = None,
           choices: tuple | None = None, cli: bool = True, flag: str | None = None, nargs: str | None = None) -> Any:
    """A config field: its default, one line of help, its range and whether (and how) it is a CLI flag."""
    meta = {"help": help, "min": min, "max": max, "gt": gt, "lt": lt, "choices": choices, "cli": cli, "flag": flag,
            "nargs": nargs}
    if default_factory is not MISSING:
        return dataclasses.field(default_factory=default_factory, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def _expected(hint: Any) -> str:
    origin = typing.get_origin(hint)
    if origin in (Union, types.UnionType):
        return " or ".join(_expected(a) for a in typing.get_args(hint))
    if hint is type(None):
        return "null"
    if origin in (tuple, list):
        plural = {int: "integers", float: "numbers", str: "strings", bool: "true/false values"}
        item = typing.get_args(hint)[0] if typing.get_args(hint) else Any
        return f"a list of {plural.get(item, _expected(item))}"
    if origin is dict or hint is dict:
        return "a mapping"
    if isinstance(hint, type) and issubclass(hint, Config):
        return f"a mapping of {hint.__name__} fields"
    names = {bool: "true or false", int: "an integer", float: "a number", str: "a string"}
    return names.get(hint, getattr(hint, "__name__", str(hint)))


class _Mismatch(Exception):
    pass


def _coerce(hint: Any, value: Any, where: str) -> Any:
    """``value`` as ``hint`` (tuples from lists, configs from mappings) or :class:`_Mismatch`."""
    origin = typing.get_origin(hint)
    if hint is Any:
        return value
    if origin in (Union, types.UnionType):
        for arg in typing.get_args(hint):
            try:
                return _coerce(arg, value, where)
            except _Mismatch:
                continue
        raise _Mismatch
    if hint is type(None):
        if value is None:
            return None
        raise _Mismatch
    if hint is bool:
        if isinstance(value, bool):
            return value
        raise _Mismatch
    if hint is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
        raise _Mismatch
    if hint is float:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            if not math.isfinite(value):
                raise ConfigError(f"{where}: expected a finite number, got {value!r}")
            return float(value)  # YAML's 20 and 20.0 are the same setting
        raise _Mismatch
    if hint is str:
        if isinstance(value, str):
            return value
        raise _Mismatch
    if origin in (tuple, list):
        if isinstance(value, (str, bytes, Mapping)) or not isinstance(value, (list, tuple)):
            raise _Mismatch
        args = typing.get_args(hint)
        item = args[0] if args else Any
        return origin(_coerce(item, v, f"{where}[{i}]") for i, v in enumerate(value))
    if origin is dict or hint is dict:
        if not isinstance(value, Mapping):
            raise _Mismatch
        args = typing.get_args(hint)
        if len(args) == 2:
            return {_coerce(args[0], k, where): _coerce(args[1], v, f"{where}.{k}") for k, v in value.items()}
        return dict(value)
    if isinstance(hint, type) and issubclass(hint, Config):
        if isinstance(value, hint):
            return value
        if isinstance(value, Mapping):
            return hint.from_dict(value, source=where)
        raise _Mismatch
    if isinstance(hint, type):
        if isinstance(value, hint):
            return value
        raise _Mismatch
    return value


def _range_text(meta: Mapping[str, Any]) -> str:
    """`` >= 1``, `` in (0, 1]``, ... for the numeric bounds in ``meta`` ('' when none)."""
    lo = ("[", meta["min"]) if meta.get("min") is not None else ("(", meta["gt"]) if meta.get("gt") is not None else None
    hi = ("]", meta["max"]) if meta.get("max") is not None else (")", meta["lt"]) if meta.get("lt") is not None else None
    if lo and hi:
        return f" in {lo[0]}{lo[1]:g}, {hi[1]:g}{hi[0]}"
    if lo:
        return f" {'>=' if lo[0] == '[' else '>'} {lo[1]:g}"
    if hi:
        return f" {'<=' if hi[0] == ']' else '<'} {hi[1]:g}"
    return ""


def describe(hint: Any, meta: Mapping[str, Any]) -> str:
    """What a field accepts, in words: 'an integer >= 1', 'one of [...]', 'a number in (0, 1] or null'."""
    if meta.get("choices") is not None:
        text = f"one of {', '.join(map(str, meta['choices']))}"
        if typing.get_origin(hint) in (tuple, list) or any(typing.get_origin(a) in (tuple, list) for a in typing.get_args(hint)):
            text = f"a list of values from {', '.join(map(str, meta['choices']))}"
        return text + " or null" if _optional(hint) else text
    return _expected(hint).replace("an integer", "an integer" + _range_text(meta), 1).replace(
        "a number", "a number" + _range_text(meta), 1)


def _optional(hint: Any) -> bool:
    return typing.get_origin(hint) in (Union, types.UnionType) and type(None) in typing.get_args(hint)


def _in_range(meta: Mapping[str, Any], value: Any) -> bool:
    if isinstance(value, Mapping):
        return all(_in_range(meta, v) for v in value.values())
    if isinstance(value, (list, tuple)):
        return all(_in_range(meta, v) for v in value)
    if value is None:
        return True
    if meta.get("choices") is not None and value not in meta["choices"]:
        return False
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return True
    return ((meta.get("min") is None or value >= meta["min"]) and (meta.get("max") is None or value <= meta["max"])
            and (meta.get("gt") is None or value > meta["gt"]) and (meta.get("lt") is None or value < meta["lt"]))


class Config:
    """Base of the options dataclasses (subclasses are ``@dataclass``; see the module docstring)."""

    _hints: ClassVar[dict[type, dict[str, Any]]] = {}
    key_noun: ClassVar[str] = "key"  # what an entry is called in messages ("option" for models)

    @classmethod
    def field_hints(cls) -> dict[str, Any]:
        if cls not in Config._hints:
            Config._hints[cls] = typing.get_type_hints(cls)
        return Config._hints[cls]

    def __post_init__(self) -> None:
        self.check_fields()
        self.validate()

    def check_fields(self) -> None:
        """Every field against its type hint and range; lists and mappings become the declared type."""
        hints = self.field_hints()
        name = type(self).__name__
        for f in fields(self):
            value = getattr(self, f.name)
            where = f"{name}.{f.name}"
            try:
                coerced = _coerce(hints[f.name], value, where)
                if not _in_range(f.metadata, coerced):
                    raise _Mismatch
            except _Mismatch:
                raise ConfigError(f"{where}: expected {describe(hints[f.name], f.metadata)}, got {value!r}") from None
            if coerced is not value:
                object.__setattr__(self, f.name, coerced)

    def validate(self) -> None:
        """Checks that involve several fields (override; raise :class:`ConfigError`)."""

    @classmethod
    def field_names(cls) -> list[str]:
        return [f.name for f in fields(cls)]

    @classmethod
    def from_dict(cls: type[C], values: Mapping[str, Any], source: str | None = None) -> C:
        """Build from a mapping; unknown keys and bad values fail naming ``source`` (a file, a flag)."""
        where = f"{source}: " if source else ""
        if not isinstance(values, Mapping):
            raise ConfigError(f"{where}expected a mapping of {cls.__name__} fields, got {type(values).__name__}")
        known = cls.field_names()
        unknown = [k for k in values if k not in known]
        if unknown:
            noun = cls.key_noun
            raise ConfigError(f"{where}unknown {noun}(s) {unknown} of {cls.__name__}; valid {noun}s: {', '.join(known)}")
        try:
            return cls(**dict(values))
        except ValueError as err:  # ConfigError, or a ValueError of a check in validate()
            raise ConfigError(f"{where}{err}") from None

    @classmethod
    def from_yaml(cls: type[C], path: str | Path, **overrides: Any) -> C:
        """Read a YAML mapping; ``overrides`` (e.g. from the command line) win over the file."""
        path = Path(path)
        try:
            loaded = yaml.safe_load(path.read_text()) or {}
        except OSError as err:
            raise ConfigError(f"{path}: cannot read the {cls.__name__} file ({err})") from err
        except yaml.YAMLError as err:
            raise ConfigError(f"{path}: not valid YAML: {err}") from err
        if not isinstance(loaded, dict):
            raise ConfigError(f"{path}: expected a mapping of {cls.__name__} keys, got {type(loaded).__name__}")
        return cls.from_dict({**loaded, **overrides}, source=str(path))

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)  # type: ignore[call-overload]

    def replace(self: C, **changes: Any) -> C:
        return dataclasses.replace(self, **changes)  # type: ignore[type-var]


# ---------------------------------------------------------------------- command-line flags


def _flag_type(hint: Any):
    """(argparse type, nargs) for a field's hint; None when the field has no flag form."""
    origin = typing.get_origin(hint)
    if origin in (Union, types.UnionType):
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        if len(args) == 1:
            return _flag_type(args[0])
        return (_yaml_value, None)  # e.g. int | dict: written as YAML
    if hint in (int, float, str):
        return (hint, None)
    if hint is bool:
        return ("bool", None)
    if origin in (tuple, list):
        inner = _flag_type(typing.get_args(hint)[0])
        return (inner[0], "+") if inner and inner[1] is None and inner[0] != "bool" else None
    if origin is dict or hint is dict or hint is Any:
        return (_yaml_value, None)
    return None


def _yaml_value(text: str) -> Any:
    """A flag value written as YAML (``{width: 8}``, ``[a, b]``, ``3``)."""
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as err:
        raise argparse.ArgumentTypeError(f"not valid YAML: {err}") from None


def flag_name(f: dataclasses.Field, prefix: str = "") -> str:
    return f.metadata.get("flag") or "--" + (prefix + f.name).replace("_", "-")


def _default_of(f: dataclasses.Field) -> Any:
    if f.default is not MISSING:
        return f.default
    if f.default_factory is not MISSING:  # type: ignore[misc]
        return f.default_factory()  # type: ignore[misc]
    return None


def add_config_arguments(parser: argparse.ArgumentParser, cls: type, *, prefix: str = "",
                         exclude: tuple[str, ...] = (), defaults: Mapping[str, str] | None = None,
                         title: str | None = None) -> list[str]:
    """One flag per CLI field of the dataclass ``cls`` (help and default shown); returns the fields added.

    Flags default to ``None`` (= not given), so a flag overrides ``--config`` only when given;
    ``defaults`` replaces the shown default where the effective one comes from elsewhere (a preset).
    """
    group = parser.add_argument_group(title or f"{cls.__name__} options")
    hints = typing.get_type_hints(cls)
    added = []
    for f in fields(cls):
        if f.name in exclude or not f.metadata.get("cli", True):
            continue
        kind = _flag_type(hints[f.name])
        if kind is None:
            continue
        if f.metadata.get("nargs"):
            kind = (kind[0], f.metadata["nargs"])
        text = f.metadata.get("help", "")
        if "(default:" not in text:
            value = _default_of(f)
            shown = (defaults or {}).get(f.name, "none" if value is None else value if isinstance(value, str) else repr(value))
            text = f"{text} (default: {shown})".strip()
        choices = f.metadata.get("choices")
        name = flag_name(f, prefix)
        dest = (prefix + f.name).replace("-", "_")
        if kind[0] == "bool":
            group.add_argument(name, dest=dest, action=argparse.BooleanOptionalAction, default=None, help=text)
        else:
            group.add_argument(name, dest=dest, type=kind[0], nargs=kind[1], default=None, help=text,
                               choices=list(choices) if choices else None,
                               metavar=None if choices else f.name.upper())
        added.append(f.name)
    return added


def given_arguments(args: argparse.Namespace, cls: type, prefix: str = "") -> dict[str, Any]:
    """The fields of ``cls`` given on the command line (flags left out are absent)."""
    out = {}
    for f in fields(cls):
        value = getattr(args, (prefix + f.name).replace("-", "_"), None)
        if value is not None:
            out[f.name] = value
    return out
