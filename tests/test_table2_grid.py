"""benchmarks/table2_grid.py reads a lockstep grid's log into where its time went."""

import pathlib
import sys

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "benchmarks"))

import table2_grid

from netm_jax.run_folder import folder_parts_line

SETUP = (
    "lockstep: setup 12.5 s (run folders: sac-uniform-osr-both 2.5, sac-netm-osr-both 9.8; learners and program 0.2), "
    "GAIL pre-fill 20.0 s"
)
LOG = f"""lockstep: 2 runs in one program: sac-uniform-osr-both, sac-netm-osr-both
precompile (init of run 1): used (waited_s 0.0, lower_s 2.1, compile_s 11.4, load_s 0.7)
precompile (round of run 1): used (waited_s 27.2, lower_s 18.4, compile_s 60.6, load_s 2.5)
gail pre-fill: round 5 | M_e 1,200/10,000 (least-filled seed) | generator success 49%
{SETUP}
lockstep: run folder sac-netm-osr-both: demonstrations_s 7.1, initial_state_s 2.6
precompile: used (waited_s 3.5, lower_s 30.1, compile_s 80.0, load_s 1.2)
lockstep: episode 50/150 | 1,000 steps/s | 2 runs, 12 agents | acc % by run: 3 9 | first chunk 61.0 s, compile included
lockstep: episode 100/150 | 12,000 steps/s | 2 runs, 12 agents | acc % by run: 7 24
lockstep: episode 150/150 | 6,000 steps/s | 2 runs, 12 agents | acc % by run: 9 30
| run | agents | wall-clock | card |
|---|---|---|---|
| `sac-uniform-osr-both` | 6 | 130 s, one program of 2 runs | NVIDIA H200 |
| `sac-netm-osr-both` | 6 | 131 s, one program of 2 runs | NVIDIA H200 |
"""


def test_a_log_by_hand():
    r = table2_grid.parse(LOG)
    assert r["setup_s"] == 12.5 and r["gail_prefill_s"] == 20.0 and r["learners_and_program_s"] == 0.2
    assert r["run_folders_s"] == {"sac-uniform-osr-both": 2.5, "sac-netm-osr-both": 9.8}
    assert r["run_folder_parts_s"] == {"sac-netm-osr-both": {"demonstrations_s": 7.1, "initial_state_s": 2.6}}
    assert r["chunk_program"] == {"waited_s": 3.5, "lower_s": 30.1, "compile_s": 80.0, "load_s": 1.2}
    assert r["siblings"]["round of run 1"]["waited_s"] == 27.2 and r["siblings"]["init of run 1"]["compile_s"] == 11.4
    assert r["first_chunk_s"] == 61.0 and r["agents"] == 12 and r["runs"] == 2 and r["complete"]
    # the steady chunks: 50 episodes x 12 agents x 100 steps at their paces
    assert r["steady_s"] == round(60_000 / 12_000 + 60_000 / 6_000, 1) and r["steady_median_steps_per_s"] == 9_000
    assert r["wall_s"] == 131.0


def test_a_grid_without_netm_and_a_cut_one():
    log = LOG.replace(", GAIL pre-fill 20.0 s", "").replace(
        "lockstep: episode 150/150 | 6,000 steps/s | 2 runs, 12 agents | acc % by run: 9 30\n", ""
    )
    r = table2_grid.parse(log)
    assert r["gail_prefill_s"] == 0.0 and not r["complete"] and r["steady_median_steps_per_s"] == 12_000


def test_reads_the_folder_parts_line_the_lockstep_grid_prints():
    line = folder_parts_line("sac-netm-osr-both", {"demonstrations": 60.14, "initial_state": 11.9})
    assert line == "lockstep: run folder sac-netm-osr-both: demonstrations_s 60.1, initial_state_s 11.9"
    assert table2_grid.parse(LOG + line + "\n")["run_folder_parts_s"]["sac-netm-osr-both"] == {
        "demonstrations_s": 60.1,
        "initial_state_s": 11.9,
    }


def test_not_a_grid_log_is_refused():
    import pytest

    with pytest.raises(ValueError, match="not a lockstep grid's log"):
        table2_grid.parse("hello\n")
