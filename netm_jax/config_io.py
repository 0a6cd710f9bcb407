"""TrainConfig to and from plain dicts (JSON / YAML files, ``--set section.field=value`` flags).

Unknown keys are refused with the closest valid name, so a typo in a config file never silently
falls back to a default.
"""

from __future__ import annotations

import dataclasses
import difflib
import json
import pathlib
import typing
from typing import Any

from netm_jax.agents.config import AgentConfig
from netm_jax.envs.config import EnvConfig
from netm_jax.gail.config import GailConfig
from netm_jax.replay import ReplayConfig
from netm_jax.reward_config import RewardConfig
from netm_jax.train_config import TrainConfig
from netm_jax.validation import ConfigError

_NESTED = {"env": EnvConfig, "agent": AgentConfig, "replay": ReplayConfig, "reward": RewardConfig, "gail": GailConfig}


def to_dict(cfg) -> dict:
    return json.loads(json.dumps(dataclasses.asdict(cfg)))


def _build(cls, data: dict, where: str):
    if not isinstance(data, dict):
        raise ConfigError(f"{where or 'config'} must be a mapping, got {type(data).__name__}")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    hints = typing.get_type_hints(cls)
    kwargs = {}
    for key, value in data.items():
        if key not in fields:
            close = difflib.get_close_matches(key, list(fields), n=1)
            hint = f"; did you mean {(where + '.' if where else '') + close[0]!r}?" if close else ""
            raise ConfigError(f"unknown config key {(where + '.' if where else '') + key!r}{hint}")
        name = f"{where}.{key}" if where else key
        if key in _NESTED:  # a section: a mapping of its fields (a bare value would reach the dataclass as it is)
            value = _build(_NESTED[key], value, name)
        else:
            value = _as_field_type(name, value, hints[key])
        kwargs[key] = value
    return cls(**kwargs)


def _as_field_type(name: str, value, hint):
    """A file's or flag's value in its field's type where that is unambiguous: a list for a tuple
    field, and numbers written the way YAML and JSON read them (YAML 1.1 reads ``3e-4`` and ``1e5``
    as strings, JSON reads ``1e6`` as a float). Everything else is left to the dataclass's checks."""
    args = [a for a in typing.get_args(hint) if a is not type(None)]
    base = args[0] if typing.get_origin(hint) is typing.Union and len(args) == 1 else hint  # Optional[X] -> X
    if typing.get_origin(base) is tuple:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{name}={value!r} must be a list, e.g. {name.split('.')[-1]}: [...]")
        return tuple(value)
    if base in (int, float) and isinstance(value, str):
        try:
            number = float(value)
        except ValueError:
            return value
        value = number if base is float else (int(number) if number.is_integer() else value)
    elif base is int and isinstance(value, float) and value.is_integer():
        value = int(value)
    return value


def from_dict(data: dict) -> TrainConfig:
    return _build(TrainConfig, data, "")


def read_run_config(run_dir) -> TrainConfig:
    """A run folder's saved ``config.json`` (resume, eval): a file that does not parse, or holds
    what no TrainConfig allows (edited by hand, or from another version), is one line naming it."""
    path = pathlib.Path(run_dir) / "config.json"
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError, UnicodeDecodeError) as err:
        raise ConfigError(f"{path} does not read: {err}") from None
    try:
        return from_dict(data)
    except (ConfigError, TypeError) as err:
        raise ConfigError(f"{path}: {err}") from None


def merge(base: dict, override: dict, where: str = "") -> dict:
    """``override``'s values over ``base``'s, section by section. A section that ``base`` holds as a
    bare value (``env: 3`` in a file) is refused, not silently replaced by the flags' fields."""
    out = dict(base)
    for k, v in override.items():
        name = f"{where}.{k}" if where else k
        if isinstance(v, dict) and k in out and not isinstance(out[k], dict):
            raise ConfigError(f"{name} must be a mapping, got {type(out[k]).__name__}")
        out[k] = merge(out[k], v, name) if isinstance(v, dict) and k in out else v
    return out


def load_file(path: str) -> dict:
    p = pathlib.Path(path)
    if not p.is_file():
        raise ConfigError(f"--config {path!r}: no such file")
    text = p.read_text()
    try:
        if p.suffix in (".yaml", ".yml"):
            import yaml

            data = yaml.safe_load(text)
        else:
            data = json.loads(text)
    except Exception as err:  # any parse error becomes one clear line
        message = " ".join(str(err).split())  # YAML's message spans lines (its context and a caret): one line
        raise ConfigError(f"--config {path!r} does not parse: {message}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"--config {path!r} must hold a mapping at the top level")
    return data


def apply_sets(data: dict, items) -> dict:
    """``--set`` items (``section.field=value``) over ``data``, in order: the last one given for a field wins."""
    for item in items:
        data = merge(data, parse_set(item))
    return data


def parse_set(item: str) -> dict:
    """``agent.hidden=[128,128]`` -> {"agent": {"hidden": [128, 128]}} (values parsed as JSON, else strings)."""
    if "=" not in item:
        raise ConfigError(f"--set {item!r} must look like section.field=value")
    path, raw = item.split("=", 1)
    try:
        value = json.loads(raw)
    except json.JSONDecodeError:
        value = raw
    out: dict[str, Any] = {}
    node = out
    parts = path.split(".")
    for part in parts[:-1]:
        node = node.setdefault(part, {})
    node[parts[-1]] = value
    return out
