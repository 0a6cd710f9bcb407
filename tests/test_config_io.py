"""TrainConfig from files and --set flags: values read as a researcher writes them, and every bad
one refused in one line that names its field, before anything is written."""

import pytest

from netm_jax import config_io
from netm_jax.cli import main
from netm_jax.train_config import TrainConfig
from netm_jax.validation import ConfigError


def _from_yaml(tmp_path, text):
    (tmp_path / "c.yaml").write_text(text)
    return config_io.from_dict(config_io.load_file(str(tmp_path / "c.yaml")))


def test_round_trip_through_a_plain_dict():
    cfg = TrainConfig()
    assert config_io.from_dict(config_io.to_dict(cfg)) == cfg


def test_numbers_as_yaml_and_json_read_them(tmp_path):
    # PyYAML (YAML 1.1) reads 3e-4 and 1e5 as strings; JSON and --set read 1e6 as a float.
    cfg = _from_yaml(tmp_path, "agent:\n  actor_lr: 3e-4\nreplay:\n  capacity: 1e5\nenv:\n  ik_iterations: 3.0\n")
    assert cfg.agent.actor_lr == 3e-4 and isinstance(cfg.agent.actor_lr, float)
    assert cfg.replay.capacity == 100_000 and isinstance(cfg.replay.capacity, int)
    assert cfg.env.ik_iterations == 3 and isinstance(cfg.env.ik_iterations, int)
    cfg = config_io.from_dict(config_io.parse_set("replay.capacity=1e6"))
    assert cfg.replay.capacity == 1_000_000 and isinstance(cfg.replay.capacity, int)
    # An optional number: set, and back to its default (None: SAC's -|A|) with JSON's null.
    assert config_io.from_dict(config_io.parse_set("agent.target_entropy=-6")).agent.target_entropy == -6
    assert config_io.from_dict(config_io.parse_set("agent.target_entropy=null")).agent.target_entropy is None
    assert config_io.from_dict(config_io.parse_set("agent.backup_entropy=false")).agent.backup_entropy is False


@pytest.mark.parametrize(
    "text, message",
    [
        ("episodes: 1.5\n", "episodes=1.5 must be an integer in [1, inf]"),
        ("episodes: ten\n", "episodes='ten' must be an integer in [1, inf]"),
        ("episodes: inf\n", "episodes='inf' must be an integer in [1, inf]"),
        ("agent:\n  hidden: 64\n", "agent.hidden=64 must be a list, e.g. hidden: [...]"),
        ("env:\n  target_amplitude: 0.1\n", "env.target_amplitude=0.1 must be a list"),
        ("env: 3\n", "env must be a mapping, got int"),
    ],
)
def test_bad_values_name_their_field(tmp_path, text, message):
    with pytest.raises(ConfigError) as err:
        _from_yaml(tmp_path, text)
    assert message in str(err.value)


@pytest.mark.parametrize("flags", [[], ["--backend", "cpu"]])
def test_a_bare_section_is_refused_even_under_flags_for_it(tmp_path, capsys, monkeypatch, flags):
    """``env: 3`` in a file was replaced without a word by the flags' env fields (or by the empty
    section the unset flags left), and the run started with the defaults."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "c.yaml").write_text("env: 3\n")
    assert main(["train", "--config", "c.yaml", "--out", "X", "--episodes", "1", "--seeds", "1", *flags]) == 2
    assert "env must be a mapping, got int" in capsys.readouterr().err
    assert not (tmp_path / "X").exists()


def test_a_file_that_does_not_parse_is_one_line(tmp_path):
    (tmp_path / "c.yaml").write_text("episodes: [1\n")
    with pytest.raises(ConfigError, match="does not parse") as err:
        config_io.load_file(str(tmp_path / "c.yaml"))
    assert "\n" not in str(err.value)


@pytest.mark.parametrize(
    "text, message",
    [
        ("{", "config.json does not read: Expecting property name"),
        ('{"seeds": 0}', "config.json: seeds=0 is out of range"),
        ("[1]", "config.json: config must be a mapping, got list"),
    ],
)
def test_a_damaged_run_config_is_one_line_for_resume_and_eval(tmp_path, capsys, text, message):
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "config.json").write_text(text)
    (tmp_path / "run" / "agent.msgpack").write_bytes(b"")
    for argv in (["train", "--resume", "--out", str(tmp_path / "run")], ["eval", str(tmp_path / "run")]):
        assert main(argv) == 2
        err = capsys.readouterr().err.strip()
        assert message in err and err.count("\n") == 0, err
