"""benchmarks/grid_log.py reads a lockstep grid's log into where its time went."""

import json
import pathlib
import sys

import pytest

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "benchmarks"))

import grid_log  # noqa: E402

LOG = """lockstep: 2 runs in one program: sac-uniform-osr-both, sac-netm-osr-both
precompile (init of run 1): used (waited_s 0.0, lower_s 2.1, compile_s 11.4, load_s 0.7)
precompile (round of run 1): used (waited_s 27.2, lower_s 18.4, compile_s 60.6, load_s 2.5)
gail pre-fill: round 5 | M_e 1,200/10,000 (least-filled seed) | generator success 49%
lockstep: setup 12.5 s (run folders: sac-uniform-osr-both 2.5, sac-netm-osr-both 9.8; learners and program 0.2), GAIL pre-fill 20.0 s
lockstep: run folder sac-netm-osr-both: demonstrations_s 7.1, initial_state_s 2.6
precompile: used (waited_s 3.5, lower_s 30.1, compile_s 80.0, load_s 1.2)
lockstep: episode 50/150 | 1,000 steps/s | 2 runs, 12 agents | acc % by run: 3 9 | first chunk 61.0 s, compile included
lockstep: episode 100/150 | 12,000 steps/s | 2 runs, 12 agents | acc % by run: 7 24
lockstep: episode 150/150 | 6,000 steps/s | 2 runs, 12 agents | acc % by run: 9 30
| run | agents | wall-clock | card |
|---|---|---|---|
| `ddpg-uniform-osr-both` | 6 | 999 s, one program of 4 runs | NVIDIA H200 |
| `sac-uniform-osr-both` | 6 | 130 s, one program of 2 runs | NVIDIA H200 |
| `sac-netm-osr-both` | 6 | 131 s, one program of 2 runs | NVIDIA H200 |
"""


def test_reads_the_folder_parts_line_train_lockstep_prints():
    from netm_jax.runner import folder_parts_line

    line = folder_parts_line("sac-netm-osr-both", {"demonstrations": 60.14, "initial_state": 11.9})
    assert line == "lockstep: run folder sac-netm-osr-both: demonstrations_s 60.1, initial_state_s 11.9"
    assert grid_log.parse(LOG + line + "\n")["run_folder_parts_s"]["sac-netm-osr-both"] == {"demonstrations_s": 60.1, "initial_state_s": 11.9}


def test_a_log_by_hand():
    r = grid_log.parse(LOG)
    assert r["setup_s"] == 12.5 and r["gail_prefill_s"] == 20.0 and r["learners_and_program_s"] == 0.2
    assert r["run_folders_s"] == {"sac-uniform-osr-both": 2.5, "sac-netm-osr-both": 9.8}
    assert r["run_folder_parts_s"] == {"sac-netm-osr-both": {"demonstrations_s": 7.1, "initial_state_s": 2.6}}
    # 12 agents x 50 episodes x 100 steps = 60,000 steps a chunk: 5 s at 12,000 steps/s, 10 s at 6,000.
    assert [c["s"] for c in r["chunks"]] == [60.0, 5.0, 10.0]
    assert r["first_chunk_s"] == 61.0 and r["steady_s"] == 15.0 and r["steady_median_steps_per_s"] == 9000.0
    assert r["precompile"] == {"waited_s": 3.5, "lower_s": 30.1, "compile_s": 80.0, "load_s": 1.2}
    assert r["precompiled"]["round of run 1"]["waited_s"] == 27.2 and r["precompiled"]["init of run 1"]["compile_s"] == 11.4
    assert r["wall_s"] == 131.0 and r["complete"]  # this program's runs only, not another program's row
    assert not grid_log.parse(LOG.replace("episode 150/150", "episode 150/1000"))["complete"]


def test_the_command_line(tmp_path, capsys):
    log, out = tmp_path / "g-sac.log", tmp_path / "g.json"
    log.write_text(LOG)
    grid_log.main([str(log), "--out", str(out)])
    assert "| g-sac.log | 12 | 12.5 s | 9.8 s | 20.0 s | 3.5 s | 61.0 s | 15.0 s | 9,000 steps/s | 131 s | yes |" in capsys.readouterr().out
    assert json.loads(out.read_text())["g-sac.log"]["agents"] == 12
    (tmp_path / "empty.log").write_text("nothing here\n")
    for bad, message in ((tmp_path / "missing.log", "is not a file"), (tmp_path / "empty.log", "not a lockstep grid's log")):
        with pytest.raises(SystemExit):
            grid_log.main([str(bad)])
        assert message in capsys.readouterr().err
