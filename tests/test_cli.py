"""The command line as a user meets it: a small CPU run, eval, plot, and its one-line errors."""

import json

import pytest

from netm_jax.cli import main

SMALL = [
    "--backend",
    "cpu",
    "--dynamics",
    "kinematic",
    "--episodes",
    "2",
    "--seeds",
    "2",
    "--warmup-steps",
    "50",
    "--set",
    "agent.hidden=[16]",
    "--capacity",
    "1000",
    "--quiet",
]


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("runs") / "small"
    assert main(["train", "--out", str(out), *SMALL]) == 0
    return out


def test_train_writes_the_run_folder(run_dir):
    for name in ("config.json", "metrics.jsonl", "agent.msgpack", "summary.json"):
        assert (run_dir / name).is_file(), name
    assert any((run_dir / "tensorboard").iterdir())
    cfg = json.loads((run_dir / "config.json").read_text())
    assert cfg["env"]["backend"] == "cpu" and cfg["agent"]["hidden"] == [16] and cfg["seeds"] == 2
    rows = [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]
    assert len(rows) == 4 and {
        "reward",
        "accuracy",
        "safe_rate",
        "success",
        "critic_loss",
        "actor_loss",
        "temperature",
    } <= set(rows[0])


def test_eval_and_plot(run_dir, capsys):
    assert main(["eval", str(run_dir), "--episodes", "1", "--json"]) == 0
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert len(result["accuracy"]["per_seed"]) == 2 and 0.0 <= result["safe_rate"]["mean"] <= 1.0
    assert main(["plot", str(run_dir), "--smooth", "1"]) == 0
    assert (run_dir / "curves.png").stat().st_size > 10_000


def test_export_eval_and_paths_of_a_policy_file(run_dir, tmp_path, capsys):
    """The exported file evaluates as its run folder does (the same episodes), in a changed scene too,
    with the expert beside it; an existing file is refused and kept; --paths draws its episodes."""
    out = tmp_path / "policy"
    assert main(["export", str(run_dir), "--out", str(out)]) == 0
    assert (tmp_path / "policy.npz").is_file() and "netm_jax.policy.load reads it" in capsys.readouterr().out
    before = (tmp_path / "policy.npz").read_bytes()
    assert _exit_code(["export", str(run_dir), "--out", str(tmp_path / "policy.npz")]) == 2
    assert "exists; pass --overwrite" in capsys.readouterr().err
    assert (tmp_path / "policy.npz").read_bytes() == before

    results = []
    for source in (run_dir, tmp_path / "policy.npz"):
        args = ["eval", str(source), "--episodes", "1", "--set", "env.obstacle_speed=[0.2,0.3]", "--json"]
        assert main(args) == 0
        printed = capsys.readouterr().out.strip().splitlines()
        assert "scene env.obstacle_speed=[0.2,0.3]" in printed[0] and "| expert" in printed[1]
        results.append(json.loads(printed[-1]))
    assert results[0] == results[1]
    assert results[0]["scenarios"] == ["static", "static"] and results[0]["sets"] == ["env.obstacle_speed=[0.2,0.3]"]
    assert len(results[0]["expert"]["accuracy"]["per_seed"]) == 2
    # A file of the first seed alone: that seed's figures in the same episodes.
    assert main(["export", str(run_dir), "--out", str(tmp_path / "one.npz"), "--seeds-per-group", "1"]) == 0
    args = ["eval", str(tmp_path / "one.npz"), "--episodes", "1", "--set", "env.obstacle_speed=[0.2,0.3]", "--json"]
    assert main(args) == 0
    one = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert one["accuracy"]["per_seed"] == results[0]["accuracy"]["per_seed"][:1]

    assert (
        main(["eval", str(tmp_path / "policy.npz"), "--episodes", "1", "--set", "env.scenario=dynamic", "--json"]) == 0
    )
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1])["scenarios"] == ["dynamic", "dynamic"]
    for argv, message in [
        (["--set", "agent.hidden=[8]"], "evaluation changes the scene only (env.FIELD=VALUE)"),
        (["--set", "env.obstacle_obs=nearest"], "changes the observation to 18 numbers; the actors read 30"),
        (["--set", "env.episode_length=0"], "episode_length=0 is out of range"),
    ]:
        assert _exit_code(["eval", str(tmp_path / "policy.npz"), *argv]) == 2
        err = capsys.readouterr().err.strip()
        assert message in err and err.count("\n") == 0, err

    assert main(["plot", str(tmp_path / "policy.npz"), "--paths", "--episodes", "1", "--out", str(tmp_path / "p")]) == 0
    assert (tmp_path / "p.png").stat().st_size > 20_000


def test_plot_out_makes_its_folder_and_refuses_in_one_line(run_dir, tmp_path, capsys):
    assert main(["plot", str(run_dir), "--out", str(tmp_path / "new" / "c.png")]) == 0
    assert (tmp_path / "new" / "c.png").is_file()
    (tmp_path / "afile").write_text("x")
    for out, message in [
        (tmp_path / "c.xyz", "Format 'xyz' is not supported"),
        (tmp_path / "afile" / "c.png", "cannot be written"),
    ]:
        capsys.readouterr()
        assert _exit_code(["plot", str(run_dir), "--out", str(out)]) == 2
        err = capsys.readouterr().err.strip()
        assert message in err and err.count("\n") == 0, err


def test_plot_out_without_a_suffix_writes_and_names_a_png(run_dir, tmp_path, capsys):
    assert main(["plot", str(run_dir), "--out", str(tmp_path / "curves")]) == 0
    assert (tmp_path / "curves.png").is_file() and f"wrote {tmp_path / 'curves.png'}" in capsys.readouterr().out


def test_version(capsys):
    from importlib import metadata

    assert _exit_code(["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"netm-jax {metadata.version('netm-jax')}"


def test_a_resumed_run_reports_its_wall_clock_with_the_earlier_calls(run_dir, tmp_path, capsys):
    import shutil

    shutil.copytree(run_dir, tmp_path / "run")
    capsys.readouterr()
    assert main(["train", "--resume", "--out", str(tmp_path / "run"), "--episodes", "3", "--quiet"]) == 0
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["episodes"] == 3 and summary["wall_s_earlier"] > 0
    total = summary["wall_s_earlier"] + summary["wall_s"]
    assert (
        f"3 episodes x 2 seeds in {summary['wall_s']:.1f} s ({total:.1f} s with the earlier calls)"
        in capsys.readouterr().out
    )


def test_eval_of_a_run_stopped_early_says_how_to_finish_it(run_dir, tmp_path, capsys):
    import shutil

    shutil.copytree(run_dir, tmp_path / "run")
    (tmp_path / "run" / "agent.msgpack").unlink()
    assert main(["eval", str(tmp_path / "run")]) == 2
    assert (
        f"agent.msgpack is missing (a run stopped early: `netm-jax train --resume --out {tmp_path / 'run'}`"
        in capsys.readouterr().err
    )


def test_existing_run_is_refused_and_kept(run_dir, capsys):
    before = (run_dir / "metrics.jsonl").read_bytes()
    assert main(["train", "--out", str(run_dir), *SMALL]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "already holds a run; pass --overwrite" in err
    assert (run_dir / "metrics.jsonl").read_bytes() == before


def test_config_file_and_flags(tmp_path, capsys):
    cfg = tmp_path / "c.yaml"
    cfg.write_text("agent:\n  algo: ddpg\n  hidden: [16]\nepisodes: 1\nreplay:\n  capacity: 500\n")
    out = tmp_path / "r"
    assert (
        main(
            [
                "train",
                "--config",
                str(cfg),
                "--out",
                str(out),
                "--backend",
                "cpu",
                "--dynamics",
                "kinematic",
                "--seeds",
                "1",
                "--quiet",
            ]
        )
        == 0
    )
    saved = json.loads((out / "config.json").read_text())
    assert saved["agent"]["algo"] == "ddpg" and saved["episodes"] == 1 and saved["replay"]["capacity"] == 500
    bad = tmp_path / "bad.json"
    bad.write_text('{"agent": {"gama": 0.5}}')
    assert main(["train", "--config", str(bad), "--out", str(tmp_path / "x")]) == 2
    assert "unknown config key 'agent.gama'; did you mean 'agent.gamma'?" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def test_fk_flag_sets_the_env_kinematics():
    """--fk is env.fk (the GPU's fast path, fk="kernel"), as --set env.fk=... would set it; a --set given after wins."""
    from netm_jax.cli import build_parser
    from netm_jax.cli import train_config as _train_config

    parse = build_parser().parse_args
    assert _train_config(parse(["train", "--out", "X", "--backend", "mjx", "--fk", "kernel"])).env.fk == "kernel"
    assert _train_config(parse(["train", "--out", "X"])).env.fk == "mjx"
    assert _train_config(parse(["train", "--out", "X", "--fk", "kernel", "--set", "env.fk=chain"])).env.fk == "chain"


def test_cpu_loop_flag_sets_the_cpu_backends_loop():
    from netm_jax.cli import build_parser
    from netm_jax.cli import train_config as _train_config

    parse = build_parser().parse_args
    assert _train_config(parse(["train", "--out", "X", "--cpu-loop", "jit"])).cpu_loop == "jit"
    assert _train_config(parse(["train", "--out", "X"])).cpu_loop == "host"
    assert _train_config(parse(["train", "--out", "X", "--set", "cpu_loop=jit"])).cpu_loop == "jit"


def _exit_code(argv) -> int:
    """main()'s status, whether it returns it or argparse exits with it."""
    try:
        return main(argv)
    except SystemExit as exc:
        return exc.code


@pytest.mark.parametrize(
    "argv, message",
    [
        (["train", "--out", "X", "--algo", "td3"], "invalid choice: 'td3'"),
        (["train", "--out", "X", "--episodes", "0"], "--episodes: must be a positive integer, got 0"),
        (
            ["train", "--out", "X", "--batch-size", "100", "--capacity", "50"],
            r"batch_size=100 is out of range: allowed in [1, 50]",
        ),
        (["train", "--out", "X", "--resume"], "--resume: 'X' holds no run (config.json is missing)"),
        (
            ["train", "--out", "X", "--resume", "--seeds", "4", "--set", "env.ik_iterations=3"],
            "--seeds, --set cannot change it (only --episodes may, to extend the run)",
        ),
        (["train", "--out", "X", "--set", "env.eps=1"], "unknown config key 'env.eps'"),
        (["train", "--out", "X", "--fk", "kernels"], "argument --fk: invalid choice: 'kernels'"),
        (["train", "--out", "X", "--cpu-loop", "device"], "argument --cpu-loop: invalid choice: 'device'"),
        # Accuracy is a fraction: the paper's 62.69 (a percentage) would never stop the run.
        (
            ["train", "--out", "X", "--stop-accuracy", "62.69"],
            "stop_accuracy=62.69 is out of range: allowed in (0.0, 1.0] (a fraction of episodes: 0.6269 for 62.69 %)",
        ),
        (["eval", "X"], "'X' is neither a run folder nor a policy file"),
        (["eval", "X", "--set", "agent.hidden=[8]"], "'X' is neither a run folder nor a policy file"),
        (["export", "X", "--out", "p.npz"], "is not a finished run folder: config.json is missing"),
        (["expert", "--seed", "-1"], "--seed: must be an integer in [0, 2147483647], got -1"),
        (["plot", "X"], "has no metrics.jsonl"),
        # demos always roll in MJX: a --backend would be accepted and ignored.
        (["demos", "--out", "X", "--backend", "cpu"], "unrecognized arguments: --backend cpu"),
    ],
)
def test_cli_errors_are_one_line_with_exit_2(argv, message, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert _exit_code(argv) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and err.count("\n") == 0, err
    assert not (tmp_path / "X").exists()


@pytest.mark.parametrize(
    "scene, message",
    [
        ("<mujoco><bad", "is not a valid MJCF file: XML parse error"),
        ("<mujoco><worldbody/></mujoco>", "must have 7 joints and actuators"),
    ],
)
def test_a_bad_scene_file_leaves_no_run_folder(scene, message, capsys, tmp_path, monkeypatch):
    """The env is built by the run, after the folder is made: its scene is checked before that."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "s.xml").write_text(scene)
    assert _exit_code(["train", "--out", "X", *SMALL, "--set", "env.scene_path=s.xml"]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and err.count("\n") == 0, err
    assert not (tmp_path / "X").exists()


def test_a_bad_demonstrations_file_leaves_no_run_folder(capsys, tmp_path, monkeypatch):
    """The file is read before the run folder is made: a retry with a good file needs no --overwrite."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "junk.npz").write_text("not a zip")
    assert _exit_code(["train", "--out", "X", "--backend", "cpu", "--replay", "netm", "--demos", "junk.npz"]) == 2
    assert "gail.demos 'junk.npz' is not an .npz archive" in capsys.readouterr().err
    assert not (tmp_path / "X").exists()


def test_every_flag_explains_itself_and_train_names_the_config_defaults():
    import argparse

    from netm_jax.cli import build_parser
    from netm_jax.train_config import TrainConfig

    parser = build_parser()
    commands = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction)).choices
    silent = [
        f"{name} {a.option_strings or a.dest}"
        for name, sub in commands.items()
        for a in sub._actions
        if not isinstance(a, argparse._HelpAction) and not a.help
    ]
    assert silent == []
    helps = {a.dest: a.help for a in commands["train"]._actions}
    d = TrainConfig()
    for dest, value in [
        ("algo", d.agent.algo),
        ("replay", d.replay.name),
        ("episodes", d.episodes),
        ("seeds", d.seeds),
        ("batch_size", d.batch_size),
        ("checkpoint_every", d.checkpoint_every),
        ("capacity", f"{d.replay.capacity:,}"),
        ("dynamics", d.env.dynamics),
    ]:
        assert helps[dest].endswith(f"(default: {value})"), (dest, helps[dest])


def test_config_prints_the_yaml_that_config_reads_back(tmp_path, capsys):
    from netm_jax.cli import build_parser, train_config

    flags = ["--algo", "ddpg", "--replay", "netm", "--seeds", "4", "--set", "env.obstacle_layout=through"]
    assert main(["config", *flags]) == 0
    text = capsys.readouterr().out
    assert text.startswith("env:\n  scenario: static\n") and "obstacle_layout: through" in text
    (tmp_path / "c.yaml").write_text(text)
    want = train_config(build_parser().parse_args(["train", "--out", "x", *flags]))
    read_back = build_parser().parse_args(["train", "--out", "x", "--config", str(tmp_path / "c.yaml")])
    assert train_config(read_back) == want
    assert main(["config", *flags, "--out", str(tmp_path / "d.yaml")]) == 0
    assert (tmp_path / "d.yaml").read_text() == text
    assert _exit_code(["config", "--set", "env.obstacle_layout=sideways"]) == 2
    err = capsys.readouterr().err.strip()
    assert "obstacle_layout" in err and "'around', 'through'" in err and err.count("\n") == 0, err
