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
from netm_jax.gail_pipeline import GailConfig
from netm_jax.replay import ReplayConfig
from netm_jax.rewards import RewardConfig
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
        if key in _NESTED and isinstance(value, dict):
            value = _build(_NESTED[key], value, f"{where}.{key}" if where else key)
        elif isinstance(value, list) and typing.get_origin(hints[key]) is tuple:
            value = tuple(value)
        kwargs[key] = value
    return cls(**kwargs)


def from_dict(data: dict) -> TrainConfig:
    return _build(TrainConfig, data, "")


def merge(base: dict, override: dict) -> dict:
    out = dict(base)
    for k, v in override.items():
        out[k] = merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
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
    except Exception as err:  # noqa: BLE001 - any parse error becomes one clear line
        raise ConfigError(f"--config {path!r} does not parse: {err}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"--config {path!r} must hold a mapping at the top level")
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
