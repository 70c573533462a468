"""The whole configuration of a run, nested by stage and section, loadable from a file.

``FacewashConfig`` holds the three stage configs (``reconstruction``: ReconConfig,
``regions``: RegionConfig, ``planning``: PlanConfig, itself nested by section). A YAML file
(or a plan.json, whose ``config`` entry is the effective configuration it was planned with)
gives any subset of the fields; command-line overrides ``section.field=value`` go on top:

    reconstruction:
      registration: chain
    planning:
      timing: {qd_scale: 0.4}
      collision: {clearance: 0.012}

Loading is typed and strict, like Drake's ``yaml_load_typed`` (which cannot build the frozen
dataclasses the stages use): an unknown key, or a value of the wrong type, is refused with
its dotted name and the file; each stage config then checks its own ranges. Units are those
of the stage configs (m, rad, s, px).
"""

from __future__ import annotations

import dataclasses
import json
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

from facewash.perception.config import ReconConfig
from facewash.planning.config import PlanConfig
from facewash.regions.config import RegionConfig

__all__ = [
    "ConfigError",
    "FacewashConfig",
    "load_config",
    "config_from_dict",
    "config_to_dict",
    "apply_overrides",
    "save_config",
    "split_names",
]

T = TypeVar("T")


class ConfigError(ValueError):
    """A configuration file or override is malformed (names the file and the dotted key)."""


@dataclass(frozen=True)
class FacewashConfig:
    """Every parameter of simulate-free processing: reconstruct -> regions -> plan."""

    # fusion and 3D landmarks (facewash.perception.config)
    reconstruction: ReconConfig = field(default_factory=ReconConfig)
    # anatomical and cleaning regions (facewash.regions.config)
    regions: RegionConfig = field(default_factory=RegionConfig)
    # motion planning, nested by section (facewash.planning.config)
    planning: PlanConfig = field(default_factory=PlanConfig)


def config_to_dict(cfg: Any) -> dict[str, Any]:
    """A config dataclass as a plain, JSON/YAML-ready nested dict (tuples become lists)."""
    return json.loads(json.dumps(dataclasses.asdict(cfg)))


def _coerce(tp: Any, value: Any, key: str) -> Any:
    """``value`` as type ``tp`` (the field's annotation), or :class:`ConfigError`."""
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(tp)
        if value is None and type(None) in args:
            return None
        errors = []
        for a in (a for a in args if a is not type(None)):
            try:
                return _coerce(a, value, key)
            except ConfigError as e:
                errors.append(str(e))
        raise ConfigError(errors[0] if errors else f"{key}: unsupported type {tp}")
    if dataclasses.is_dataclass(tp):
        raise ConfigError(f"{key}: expected a mapping of its fields, got {value!r}")
    if origin is tuple:
        if not isinstance(value, list | tuple):
            raise ConfigError(f"{key}: expected a list, got {value!r}")
        args = typing.get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(args[0], v, f"{key}[{i}]") for i, v in enumerate(value))
        if len(args) != len(value):
            raise ConfigError(f"{key}: expected {len(args)} values, got {len(value)}")
        return tuple(
            _coerce(a, v, f"{key}[{i}]") for i, (a, v) in enumerate(zip(args, value, strict=True))
        )
    if tp is bool:
        if isinstance(value, bool):
            return value
    elif tp is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
    elif tp is float:
        if isinstance(value, int | float) and not isinstance(value, bool):
            return float(value)
    elif tp is str:
        if isinstance(value, str):
            return value
    else:
        raise ConfigError(f"{key}: fields of type {tp} cannot be set from a file")
    raise ConfigError(f"{key}: expected {tp.__name__}, got {value!r}")


def config_from_dict(schema: type[T], data: Any, base: T | None = None, key: str = "") -> T:
    """Build the frozen dataclass ``schema`` from the nested dict ``data`` on top of ``base``
    (default: the schema's defaults). Unknown keys and wrong types raise :class:`ConfigError`
    naming the dotted key; range errors of the stage configs are re-raised as ConfigError."""
    base = schema() if base is None else base
    if not isinstance(data, dict):
        raise ConfigError(f"{key or 'config'}: expected a mapping, got {data!r}")
    hints = typing.get_type_hints(schema)
    names = [f.name for f in dataclasses.fields(schema) if f.init]
    unknown = [k for k in data if k not in names]
    if unknown:
        where = f"{key}." if key else ""
        raise ConfigError(f"unknown key {where}{unknown[0]} (known: {', '.join(names)})")
    values = {}
    for name, value in data.items():
        sub = f"{key}.{name}" if key else name
        tp = hints[name]
        if dataclasses.is_dataclass(tp):
            values[name] = config_from_dict(tp, value, getattr(base, name), sub)
        else:
            values[name] = _coerce(tp, value, sub)
    try:
        return dataclasses.replace(base, **values)
    except ConfigError:
        raise
    except ValueError as e:
        raise ConfigError(f"{key or 'config'}: {e}") from e


def _parse_override(text: str) -> tuple[list[str], Any]:
    """``a.b.c=value`` -> (["a", "b", "c"], value parsed as YAML: 0.4, true, chain, [1, 2])."""
    import yaml

    if "=" not in text:
        raise ConfigError(f"override {text!r}: expected section.field=value")
    path, raw = text.split("=", 1)
    keys = [k for k in path.strip().split(".") if k]
    if not keys:
        raise ConfigError(f"override {text!r}: no key before '='")
    try:
        value = yaml.safe_load(raw)
    except yaml.YAMLError as e:
        raise ConfigError(f"override {text!r}: value is not valid YAML ({e})") from None
    return keys, value


def apply_overrides(cfg: FacewashConfig, overrides: list[str]) -> FacewashConfig:
    """``cfg`` with each ``section.field=value`` override applied in order (strict)."""
    for text in overrides:
        keys, value = _parse_override(text)
        data: Any = value
        for k in reversed(keys):
            data = {k: data}
        try:
            cfg = config_from_dict(FacewashConfig, data, cfg)
        except ConfigError as e:
            raise ConfigError(f"override {text!r}: {e}") from None
    return cfg


def _read_file(path: Path) -> dict[str, Any]:
    """The config mapping in a YAML file, or the ``config`` entry of a plan.json."""
    import yaml

    try:
        text = path.read_text(encoding="utf-8")
    except OSError as e:
        raise ConfigError(f"{path}: cannot read the config file ({e.strerror or e})") from None
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as e:
        raise ConfigError(f"{path}: not valid YAML ({e})") from None
    if doc is None:
        return {}
    if isinstance(doc, dict) and doc.get("format") == "facewash.plan/1":
        if "config" not in doc:
            raise ConfigError(f"{path}: plan.json has no 'config' (planned before configs)")
        doc = doc["config"]
    if not isinstance(doc, dict):
        raise ConfigError(f"{path}: expected a mapping of sections, got {type(doc).__name__}")
    return doc


def load_config(
    path: str | Path | None = None, overrides: list[str] | None = None
) -> FacewashConfig:
    """The effective configuration: defaults <- the file ``path`` (YAML, or a plan.json's
    embedded ``config``) <- ``overrides`` (``section.field=value``). Errors name the file."""
    cfg = FacewashConfig()
    if path is not None:
        p = Path(path)
        try:
            cfg = config_from_dict(FacewashConfig, _read_file(p))
        except ConfigError as e:
            if str(e).startswith(str(p)):
                raise
            raise ConfigError(f"{p}: {e}") from None
    return apply_overrides(cfg, list(overrides or []))


def save_config(cfg: FacewashConfig, path: str | Path) -> Path:
    """Write ``cfg`` as a YAML file that :func:`load_config` reads back to the same config."""
    import yaml

    p = Path(path)
    p.write_text(yaml.safe_dump(config_to_dict(cfg), sort_keys=False), encoding="utf-8")
    return p


def split_names(text: str | None, option: str) -> list[str] | None:
    """``"a, b"`` -> ``["a", "b"]``; None for None; an empty list (``","``) is refused
    naming ``option``."""
    if text is None:
        return None
    names = [n.strip() for n in text.split(",") if n.strip()]
    if not names:
        raise ConfigError(f"{option} {text!r}: no name given (omit the option for all)")
    return names
