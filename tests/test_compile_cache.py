"""netm_jax/compile_cache.py: where the commands' persistent compile cache goes, how it is turned off,
and that a command run in a fresh process writes its programs there."""

import json
import os
import pathlib
import subprocess
import sys

import jax
import pytest

from netm_jax import compile_cache, config_io, envs
from netm_jax.agents.config import AgentConfig
from netm_jax.train_config import TrainConfig
from netm_jax.validation import ConfigError


def test_the_folder_is_named_by_the_variable_else_xdg_else_home(tmp_path, monkeypatch):
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert compile_cache.chosen_dir({}) == (tmp_path / "home" / ".cache" / "netm-jax" / "jax", False)
    assert compile_cache.chosen_dir({"XDG_CACHE_HOME": "/x"}) == (pathlib.Path("/x/netm-jax/jax"), False)
    assert compile_cache.chosen_dir({"NETM_JAX_COMPILE_CACHE": "/y", "XDG_CACHE_HOME": "/x"}) == (
        pathlib.Path("/y"),
        True,
    )
    for off in ("off", "OFF", "", " "):
        assert compile_cache.chosen_dir({"NETM_JAX_COMPILE_CACHE": off}) == (None, True)


@pytest.fixture
def no_jax_cache_dir():
    """jax.config without a cache folder for the test (the suite's conftest sets one), restored after."""
    before = jax.config.jax_compilation_cache_dir, jax.config.jax_persistent_cache_min_compile_time_secs
    jax.config.update("jax_compilation_cache_dir", None)
    yield
    jax.config.update("jax_compilation_cache_dir", before[0])
    jax.config.update("jax_persistent_cache_min_compile_time_secs", before[1])


def test_jax_own_setting_wins():
    # conftest.py has set jax_compilation_cache_dir: enable() keeps it, whatever the variable says.
    before = jax.config.jax_compilation_cache_dir
    assert before and compile_cache.enable({"NETM_JAX_COMPILE_CACHE": "/nowhere"}) == before
    assert jax.config.jax_compilation_cache_dir == before


def test_enable_sets_the_folder_or_refuses_a_bad_one(tmp_path, monkeypatch, capsys, no_jax_cache_dir):
    assert (
        compile_cache.enable({"NETM_JAX_COMPILE_CACHE": "off"}) is None and jax.config.jax_compilation_cache_dir is None
    )
    named = tmp_path / "named" / "cache"
    assert compile_cache.enable({"NETM_JAX_COMPILE_CACHE": str(named)}) == str(named) and named.is_dir()
    assert jax.config.jax_compilation_cache_dir == str(named)
    assert jax.config.jax_persistent_cache_min_compile_time_secs == compile_cache.MIN_COMPILE_S
    jax.config.update("jax_compilation_cache_dir", None)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 2.0)  # JAX's variable set: kept
    compile_cache.enable({"NETM_JAX_COMPILE_CACHE": str(named), "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "2"})
    assert jax.config.jax_persistent_cache_min_compile_time_secs == 2.0
    jax.config.update("jax_compilation_cache_dir", None)
    blocker = tmp_path / "a-file"
    blocker.write_text("x")
    with pytest.raises(
        ConfigError, match=r"NETM_JAX_COMPILE_CACHE=.*a-file.*cannot make the folder.*NETM_JAX_COMPILE_CACHE=off"
    ):
        compile_cache.enable({"NETM_JAX_COMPILE_CACHE": str(blocker / "cache")})
    # The default folder unusable: a warning, and the command runs without a cache.
    assert compile_cache.enable({"XDG_CACHE_HOME": str(blocker)}) is None
    assert "warning: no compile cache" in capsys.readouterr().err and jax.config.jax_compilation_cache_dir is None
    assert blocker.read_text() == "x"  # nothing written over the file


def test_a_bad_cache_folder_is_one_line_from_the_command(tmp_path, capsys, monkeypatch, no_jax_cache_dir):
    from netm_jax import cli

    (tmp_path / "f").write_text("x")
    monkeypatch.setenv("NETM_JAX_COMPILE_CACHE", str(tmp_path / "f" / "cache"))
    assert cli.main(["expert", "--episodes", "1"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("netm-jax expert: error: NETM_JAX_COMPILE_CACHE=") and len(err.strip().splitlines()) == 1


def _train(config, out, env) -> str:
    cmd = [sys.executable, "-m", "netm_jax.cli", "train", "--config", str(config), "--out", str(out), "--quiet"]
    return subprocess.run(cmd, check=True, env=env, capture_output=True, text=True, timeout=600).stderr


def test_a_command_in_a_fresh_process_fills_the_cache_and_gives_the_same_run(tmp_path):
    cfg = TrainConfig(
        env=envs.make_config("static", "osr", "cpu", dynamics="kinematic", episode_length=5, success_window=2),
        agent=AgentConfig(hidden=(16,)),
        episodes=2,
        seeds=1,
        batch_size=8,
        warmup_steps=6,
        chunk_episodes=1,
    )
    config = tmp_path / "config.json"
    config.write_text(json.dumps(config_io.to_dict(cfg)))
    cache = tmp_path / "cache"
    jax_own = (
        "JAX_COMPILATION_CACHE_DIR",
        "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS",
    )  # so the module's defaults apply
    env = {k: v for k, v in os.environ.items() if k not in jax_own}
    env.update(JAX_PLATFORMS="cpu", NETM_JAX_COMPILE_CACHE=str(cache))
    _train(config, tmp_path / "cold", env)
    entries = sorted(p.name for p in cache.iterdir())
    assert entries  # the run's programs
    log = _train(config, tmp_path / "warm", {**env, "JAX_LOG_COMPILES": "1"})  # JAX then logs each cache hit
    assert "Persistent compilation cache hit" in log

    def rows(d):
        return (d / "metrics.jsonl").read_text()

    assert rows(tmp_path / "warm") == rows(tmp_path / "cold")
    assert (tmp_path / "warm" / "agent.msgpack").read_bytes() == (tmp_path / "cold" / "agent.msgpack").read_bytes()
    # Entries cut short (a run killed while JAX wrote them): read as misses, with JAX's warning; the run is the same.
    for e in cache.iterdir():
        if e.is_file():
            e.write_bytes(e.read_bytes()[: e.stat().st_size // 2])
    log = _train(config, tmp_path / "cut", env)
    assert "Error reading persistent compilation cache entry" in log
    assert rows(tmp_path / "cut") == rows(tmp_path / "cold")
    off = tmp_path / "off-cache"
    _train(config, tmp_path / "off", {**env, "NETM_JAX_COMPILE_CACHE": "off", "XDG_CACHE_HOME": str(off)})
    assert not off.exists() and sorted(p.name for p in cache.iterdir()) == entries
