"""The config base: one loader (types, ranges, unknown keys, non-finite numbers) and the CLI flags it makes."""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass

import pytest

from graspstate.cli import _COMMANDS, build_parser
from graspstate.config import Config, ConfigError, add_config_arguments, given_arguments, option


@dataclass(frozen=True)
class Inner(Config):
    gain: float = option(1.0, "a gain", gt=0)


@dataclass(frozen=True)
class Outer(Config):
    count: int = option(3, "how many", min=1)
    names: tuple[str, ...] = option(("a",), "which", choices=("a", "b"))
    rate: float | None = option(None, "a rate", gt=0, max=1)
    inner: Inner = option(default_factory=Inner, help="nested")
    flag: bool = option(False, "a switch")

    def validate(self) -> None:
        if self.count == 2 and self.flag:
            raise ConfigError("Outer: count 2 and flag together")


def test_types_ranges_and_non_finite_numbers_are_checked():
    for values, message in [({"count": 0}, "Outer.count: expected an integer >= 1, got 0"),
                            ({"count": 1.5}, "Outer.count: expected an integer >= 1"),
                            ({"count": True}, "Outer.count: expected an integer"),
                            ({"names": ["c"]}, "Outer.names: expected a list of values from a, b"),
                            ({"rate": 1.5}, r"Outer.rate: expected a number in \(0, 1\] or null, got 1.5"),
                            ({"rate": math.nan}, "Outer.rate: expected a finite number, got nan"),
                            ({"flag": "yes"}, "Outer.flag: expected true or false"),
                            ({"count": 2, "flag": True}, "count 2 and flag together"),
                            ({"inner": {"gain": -1}}, "Inner.gain: expected a number > 0")]:
        with pytest.raises(ConfigError, match=message):
            Outer.from_dict(values)


def test_lists_become_tuples_and_mappings_nested_configs(tmp_path):
    config = Outer.from_dict({"names": ["a", "b"], "inner": {"gain": 2.0}})
    assert config.names == ("a", "b") and config.inner == Inner(gain=2.0)
    path = tmp_path / "outer.yaml"
    path.write_text("count: 4\ninner: {gain: 3}\n")
    assert Outer.from_yaml(path, flag=True) == Outer(count=4, inner=Inner(gain=3), flag=True)
    path.write_text("cuont: 4\n")
    with pytest.raises(ConfigError, match=r"outer.yaml: unknown key\(s\) \['cuont'\] of Outer; valid keys: count"):
        Outer.from_yaml(path)
    path.write_text("- 1\n")
    with pytest.raises(ConfigError, match="expected a mapping"):
        Outer.from_yaml(path)


def test_flags_come_from_the_fields_with_help_and_default():
    parser = argparse.ArgumentParser()
    added = add_config_arguments(parser, Outer)
    assert added == ["count", "names", "rate", "flag"]  # a nested config has no single flag
    helps = {a.dest: a.help for a in parser._actions if a.dest != "help"}
    assert helps["count"] == "how many (default: 3)" and helps["rate"] == "a rate (default: none)"
    args = parser.parse_args(["--count", "5", "--names", "a", "b", "--flag"])
    assert given_arguments(args, Outer) == {"count": 5, "names": ["a", "b"], "flag": True}
    assert given_arguments(parser.parse_args([]), Outer) == {}  # flags left out do not override a file


def test_every_option_of_every_command_has_help_that_shows_its_default():
    missing = []
    for name, *_ in _COMMANDS:
        parser = build_parser([name])
        sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction)).choices[name]
        for action in sub._actions:
            if action.dest == "help":
                continue
            text = action.help or ""
            if not ("(default:" in text or "(required" in text or action.required):
                missing.append(f"{name} {'/'.join(action.option_strings) or action.dest}: {text!r}")
    assert not missing, "\n".join(missing)
